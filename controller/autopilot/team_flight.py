"""The controller process: the autopilot of every team vehicle, flying them in lockstep.

Run as ``python -m quadcosim.controller.autopilot.team_flight --config RUN.toml`` (the scenario runner does) or
call :func:`fly_team`. It connects to each team vehicle's gateway over its HIL link
(:class:`~quadcosim.controller.autopilot.hil_client.HilClient`), builds one
:class:`~quadcosim.controller.laws.cascade.Cascade` per vehicle (nominal parameters from the vehicle
definition, inner loop ``anfis`` or ``backstepping``) and the
:class:`~quadcosim.controller.team.planner.TeamPlanner`, and flies:

**Lockstep for the team, pipelined.** A step's planner runs as soon as the leader's frame set
of that time is in (with the obstacles' positions for that time from their broadcasts,
:class:`~quadcosim.controller.autopilot.traffic.TrafficReceiver`), and each vehicle is answered
as soon as its own set is in, while the gateway steps the others; a step begins only when
every vehicle has been answered for the one before. An answer depends only on the bytes
received, never on their order, so a run is deterministic.

**Real time** (gateways pacing the plant to the wall clock): every frame set is answered as
soon as it arrives, with the latest state of the others for the planner.

Start ``hover``: the gateways start the vehicles in flight, armed from the first answer.
Start ``ground``: the vehicles rest on the ground, are armed at the first answer and take off
along the planner's climb to the formation altitude (mode ``takeoff``), then fly.

Per vehicle it writes the raw control CSV (:mod:`.control_log`) and, every ~0.2 s of wall
time, a status file (JSON: ``t`` [s], ``steps``, ``phase``) for the progress bar. Exit status:
0 done, 2 bad config, 3 a link failed (its message on stderr and in the status file), 130
interrupted.

Its run config: :mod:`quadcosim.controller.autopilot.run_config`.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from quadcosim.controller.autopilot import compiled_team
from quadcosim.controller.autopilot.cascades import build_cascade, make_estimator
from quadcosim.controller.autopilot.control_log import ControlLog
from quadcosim.controller.autopilot.fleet_link import FleetLink, RunEnded
from quadcosim.controller.autopilot.hil_client import HilClient, LinkClosed
from quadcosim.controller.autopilot.process import Status, process_main
from quadcosim.controller.autopilot.run_config import RunConfig
from quadcosim.controller.autopilot.traffic import TrafficReceiver
from quadcosim.controller.groundstation.hook import ground_link_hook
from quadcosim.controller.laws.cascade import CascadeOutput
from quadcosim.controller.laws.native import CompiledCascade
from quadcosim.controller.laws.types import PositionReference, VehicleState
from quadcosim.controller.team.planner import TeamPlanner
from quadcosim.core import ports
from quadcosim.core.geo import Home
from quadcosim.core.link.numbering import MAX_SYSTEMS, system_id, unique_on_one_network

log = logging.getLogger(__name__)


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
    #: the compiled team step's calls (reading, decoding, cascades, answers, control rows of the
    #: whole team; :mod:`.compiled_team`), when it flies
    team: float = 0.0
    #: CPU time of this process over the flight (user + system): unlike the wall times above,
    #: it does not count time the machine gave to other processes
    cpu: float = 0.0
    #: the waits (quadcosim.core.waiting.Waiter.counters): how many spun, were caught spinning,
    #: blocked, lost the core, backed off
    waiting: dict = field(default_factory=dict)
    #: True when the cascades, codec and gateway step ran compiled (False: the Python reference)
    compiled: bool = False

    def as_dict(self) -> dict[str, float]:
        d = {k: getattr(self, k) for k in ("steps", "wall", "wait", "receive", "planner", "cascades", "traffic", "io", "team", "cpu")}
        d["waiting"] = dict(self.waiting)
        d["compiled"] = self.compiled
        if self.steps:
            d["per_step_us"] = 1e6 * self.wall / self.steps
            d["per_step_control_us"] = 1e6 * (self.planner + self.cascades + self.team) / self.steps
        return d


#: hook called every control step for each team vehicle: (index, state, output, armed, mode).
#: A hook with a method ``step_values(index, state_floats, control_floats, armed, mode)`` is
#: called through it instead, with the 13 floats of the state (``VehicleState.values``) and the
#: 11 of the cascade (``Cascade.step_values``), so that no objects are built for it
StepHook = Callable[[int, VehicleState, CascadeOutput, bool, str], None]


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
                  answer_all: Callable[[Sequence[int]], None], stop: Callable[[], bool] | None) -> None:  # fmt: skip
    """Real time: every frame set is answered as soon as it arrives (those that came together,
    together), the planner run for the latest time among them with the latest state of the
    others (once every vehicle has sent one); a time planned already is planned again only for
    a fresh state of the leader.

    The plan's time never goes back: with network jitter a vehicle's older frame set may come
    after a newer one of another vehicle; it is answered with the references of the latest
    time planned (at most the jitter ahead of its own time).
    """
    clients = fleet.clients
    plan_us = -1
    while True:
        if stop is not None and stop():
            return
        try:
            fresh = fleet.gather(need_all=any(c.values is None for c in clients))
        except RunEnded:
            return
        latest = max(plan_us, max(clients[i].time_usec for i in fresh))
        if latest > plan_us or leader in fresh:
            plan_us = latest
            plan(plan_us)
        answer_all(fresh)
        if plan_us >= end_usec:
            return


class TeamStep:
    """The team's work at each control step, for the lockstep and real-time loops: :meth:`plan`
    runs the planner for a time, :meth:`answer` one vehicle's cascade on its fresh state.

    Parameters
    ----------
    scenario : quadcosim.core.schema.scenario.Scenario
    cfg : RunConfig
    clients : list of HilClient
        One per team vehicle, in team order.
    cascades : list of Cascade
        One per team vehicle.
    planner : TeamPlanner
    logs : list of ControlLog
        One per team vehicle.
    traffic : TrafficReceiver or None
        The obstacles' broadcasts (None without moving obstacles).
    hooks : sequence of StepHook
        Called after each vehicle's answer with the full output objects (or with plain floats,
        see :data:`StepHook`).
    grace_usec : int
        Simulation time [µs] after which a link the gateway closed is the end, not a failure.
    status : Status
    timing : TeamTiming
        Where the wall time goes, accumulated here.
    """

    def __init__(self, scenario, cfg: RunConfig, clients: list[HilClient], cascades: list, planner, logs: list[ControlLog],
                 traffic: TrafficReceiver | None, hooks: Sequence[StepHook], grace_usec: int, status: Status,
                 timing: TeamTiming) -> None:  # fmt: skip
        self.scenario = scenario
        self.clients = clients
        self.cascades = cascades
        self.omega_max = [c.params.omega_max for c in cascades]
        self.planner = planner
        self.logs = logs
        self.traffic = traffic
        self.hooks = tuple(h for h in hooks if not callable(getattr(h, "step_values", None)))
        self.value_hooks = tuple(h.step_values for h in hooks if callable(getattr(h, "step_values", None)))
        self.grace_usec = grace_usec
        self.status = status
        self.timing = timing
        self.dt = scenario.dt
        self.lockstep = scenario.mode == "lockstep"
        self.estimating = scenario.state_source == "estimator"
        #: lockstep waits for the broadcast of this very time (determinism); real time takes the latest
        self.broadcast_wait = cfg.broadcast_wait if self.lockstep else 0.0
        self.climb_time = planner.climb_time if scenario.start == "ground" else 0.0
        # the hot path carries each state as its 13 floats; VehicleState objects are built only
        # where they are used: the leader's for the planner, every one for the hooks
        self.states: list[VehicleState | None] = [None] * len(clients)
        # the planner's output for the step being answered
        self.refs: Sequence[Sequence[float]] = ()
        self.mode = ""
        self.armed: Sequence[bool] = ()
        #: the planner's references as one array (:meth:`.TeamPlanner.update_array`, for the compiled team step)
        self.array_refs = False

    def plan(self, t_us: int, leader_values: Sequence[float] | None = None) -> None:
        """Run the planner for time ``t_us`` [µs] (the leader's state of that time is in; its 13
        floats ``leader_values`` when the caller holds them, else its client's)."""
        t = t_us / 1e6
        planner, timing = self.planner, self.timing
        a = time.perf_counter()
        tracks = self.traffic.tracks_at(t_us, self.broadcast_wait) if self.traffic is not None else None
        b = time.perf_counter()
        leader = planner.leader
        if not planner.senses_leader:
            self.states[leader] = None
        elif leader_values is not None:
            self.states[leader] = VehicleState.from_values(leader_values)
        else:
            self.states[leader] = self.clients[leader].state
        if self.array_refs:
            self.refs = compiled_team.Rows(planner.update_array(t, self.states, tracks))
        else:
            self.refs = planner.update_values(t, self.states, tracks)
        self.mode = "takeoff" if t < self.climb_time else planner.mode
        self.armed = planner.armed
        timing.traffic += b - a
        timing.planner += time.perf_counter() - b
        timing.steps += 1
        self.status.write(phase="flying", t=t, steps=timing.steps, duration=self.scenario.duration)

    def answer(self, i: int) -> None:
        """Vehicle ``i``'s cascade on its fresh state and the step's reference; send, log, hooks."""
        self._finish(i, *self._command(i))

    def answer_all(self, indices: Sequence[int]) -> None:
        """:meth:`answer` for the vehicles ``indices``, every answer sent before any is logged
        or handed to the hooks, so that the gateway finds them together."""
        sent = [self._command(i) for i in indices]
        for i, (v, state, out) in zip(indices, sent):
            self._finish(i, v, state, out)

    def _command(self, i: int) -> tuple:
        """Vehicle ``i``'s cascade, and its answer sent: ``(v, state, out)``, ``v`` the 11 floats
        of :meth:`.Cascade.step_values`, ``state`` and ``out`` the objects for the hooks (None
        without object hooks)."""
        c0 = time.perf_counter()
        client = self.clients[i]
        ref = self.refs[i]
        state = out = None
        if self.hooks:
            # the hooks take the full output objects (the same numbers as step_floats)
            state = self.states[i] = client.state
            cascade = self.cascades[i]
            if isinstance(cascade, CompiledCascade):
                v = cascade.step_floats(client.values, ref, self.dt)
                out = cascade.output(v)
            else:
                out = cascade.step(state, PositionReference.from_values(ref), self.dt)
                v = (*out.attitude_ref.euler.tolist(), *out.commands.as_array().tolist(), *out.omega.tolist())
        else:
            v = self.cascades[i].step_floats(client.values, ref, self.dt)
        e = time.perf_counter()
        try:
            client.send_rotor_speeds(v[7], v[8], v[9], v[10], self.omega_max[i], armed=self.armed[i], lockstep=self.lockstep)
        except LinkClosed:
            if client.time_usec < self.grace_usec:
                raise
            # real time: the gateway ended while older frames were being answered
        timing = self.timing
        timing.cascades += e - c0
        timing.io += time.perf_counter() - e
        return v, state, out

    def _finish(self, i: int, v: Sequence[float], state: VehicleState | None, out: CascadeOutput | None) -> None:
        """Vehicle ``i``'s control row and hooks, after its answer ``v`` was sent."""
        f = time.perf_counter()
        client = self.clients[i]
        ref = self.refs[i]
        armed, mode = self.armed[i], self.mode
        self.logs[i].write_values(client.time_usec, ref[0], ref[1], ref[2], v, mode,
                                  client.values[1:10] if self.estimating else ())  # fmt: skip
        g = time.perf_counter()
        for hook in self.hooks:
            hook(i, state, out, armed, mode)
        for value_hook in self.value_hooks:
            value_hook(i, client.values, v, armed, mode)
        timing = self.timing
        timing.io += g - f
        timing.cascades += time.perf_counter() - g


def fly_team(scenario, cfg: RunConfig, hooks: Sequence[StepHook] = (), stop: Callable[[], bool] | None = None) -> TeamTiming:
    """Fly the scenario's team until its duration; return where the wall time went.

    Parameters
    ----------
    scenario : quadcosim.core.schema.scenario.Scenario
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
    inner = cfg.controller or scenario.controller
    lockstep = scenario.mode == "lockstep"
    dt_usec = int(round(scenario.dt * 1e6))
    end_usec = scenario.steps * dt_usec
    home = Home(scenario.home.lat, scenario.home.lon, scenario.home.alt)
    team = scenario.team
    status = Status(cfg.status_file)
    timing = TeamTiming()

    cascades = [build_cascade(v.vehicle, inner) for v in team]
    planner = TeamPlanner(scenario)
    estimating = scenario.state_source == "estimator"
    logs = [ControlLog(Path(cfg.spool_dir) / f"{i + 1}_{v.name}.control.spool", scenario.results.decimation, scenario.dt,
                       estimate=estimating) for i, v in enumerate(team)]  # fmt: skip
    traffic = TrafficReceiver(scenario, cfg.traffic_port, cfg.port_offset, home) if scenario.moving_obstacles else None
    # "connecting" also says the traffic port listens: obstacle pilots may start broadcasting
    status.write(force=True, phase="connecting", t=0.0, steps=0, duration=scenario.duration)
    exact = scenario.state_source == "ground_truth"
    clients = [HilClient(system_id(i), ports.hil_port(i, cfg.port_offset), home=home, name=f"vehicle {i} ({v.name})",
                         estimator=make_estimator(scenario, home), odometry=exact) for i, v in enumerate(team)]  # fmt: skip
    fleet = None
    team_core = None
    links: list = []
    ground_hook = None
    if cfg.ground_links:
        if not unique_on_one_network(len(team)):
            raise ValueError(f"ground links need a system id of its own for each of the {len(team)} team vehicles on one "
                             f"network, and MAVLink has {MAX_SYSTEMS}: fly without --ground-links")
        ground_hook, links = ground_link_hook(scenario, cfg.port_offset, planner, cascades)
        hooks = (*hooks, ground_hook)
    # a link the gateway closes once its vehicle has reached the end is the end, not a failure:
    # in lockstep the leader, answered first, may see its link close while the others'
    # last frame sets are still read; in real time frames of the last 0.5 s may be in flight
    grace = end_usec if lockstep else max(0, end_usec - int(0.5e6))
    team_step = TeamStep(scenario, cfg, clients, cascades, planner, logs, traffic, hooks, grace, status, timing)
    t_wall0 = time.monotonic()
    cpu0 = time.process_time()
    try:
        deadline = time.monotonic() + cfg.connect_timeout
        for c in clients:
            c.connect(timeout=max(0.1, deadline - time.monotonic()))
        fleet = FleetLink(clients, cfg.frame_timeout, grace, cfg.spin_wait if lockstep else 0.0)  # real time never spins
        status.write(force=True, phase="flying", t=0.0, steps=0, duration=scenario.duration)
        t_wall0 = time.monotonic()
        cpu0 = time.process_time()
        if compiled_team.usable(team_step):
            team_core = compiled_team.CompiledTeam(team_step, fleet, grace)
            if lockstep:
                team_core.fly(planner.leader, dt_usec, end_usec, stop)
            else:
                team_core.fly_realtime(planner.leader, end_usec, stop)
        elif lockstep:
            _fly_lockstep(fleet, planner.leader, dt_usec, end_usec, team_step.plan, team_step.answer, stop)
        else:
            _fly_realtime(fleet, planner.leader, end_usec, team_step.plan, team_step.answer_all, stop)
    finally:
        timing.wall = time.monotonic() - t_wall0
        timing.cpu = time.process_time() - cpu0
        if fleet is not None:
            timing.wait = fleet.wait_time
            timing.receive = fleet.receive_time
            timing.waiting = fleet.waiter.counters
        timing.compiled = any(isinstance(c, CompiledCascade) for c in cascades)
        if team_core is not None:
            team_core.finish()
        _close_all(logs, fleet, clients, traffic, links)
        if ground_hook is not None:
            ground_hook.close()
        for ev in planner.events:
            log.info("planner t = %.2f s: %s: %s", ev.t, ev.kind, ev.detail)
    traffic_counts = traffic.counters() if traffic is not None else {}
    if traffic_counts.get("forged"):
        log.warning("%d forged obstacle report(s) dropped (not from an obstacle's own socket)", traffic_counts["forged"])
    status.write(force=True, phase="done", t=scenario.duration, steps=timing.steps, duration=scenario.duration,
                 timing=timing.as_dict(), events=[[e.t, e.kind, e.detail] for e in planner.events],
                 traffic=traffic_counts)  # fmt: skip
    return timing


def _close_all(logs, fleet: FleetLink | None, clients, traffic, links) -> None:
    """Close everything a flight opened: control logs, links, the traffic receiver, ground links."""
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


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quadcosim.controller.autopilot.team_flight --config RUN.toml``; see the module docstring."""
    return process_main(argv, "python -m quadcosim.controller.autopilot.team_flight", __doc__.splitlines()[0], "controller",
                        fly_team, (LinkClosed, TimeoutError, ConnectionError, RuntimeError, ValueError), status=True)


if __name__ == "__main__":
    sys.exit(main())
