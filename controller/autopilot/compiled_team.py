"""The lockstep team loop with the per-vehicle work in one compiled call.

:class:`CompiledTeam` flies what :func:`.team_flight._fly_lockstep` and :class:`.team_flight.TeamStep`
fly, with the per-step, per-vehicle work of the whole team in ``native/team_module.c``
(``quadcosim.controller.autopilot._team``): for each link the poller reports ready it reads the
socket once, parses the frames with the compiled codec, completes the frame set as
:meth:`.HilClient.feed` does, decodes the state, and for a set of the step being answered runs
the vehicle's compiled cascade (the very ``qc_cascade`` inside its
:class:`~quadcosim.controller.laws.native.CompiledCascade`, reached through the cascade module's
capsule), encodes ``HIL_ACTUATOR_CONTROLS`` (and ``HEARTBEAT`` when due) with the vehicle's own
encoder, sends the answer in one write and keeps the control row (handed to the vehicle's
:class:`.ControlLog` in blocks). Python keeps the loop's order (the leader's set, the planner, the
answers), the waits (:class:`quadcosim.core.waiting.Waiter`) and everything rare.

**The reference stays.** The compiled call mirrors the HilClient fields it flies on; whatever is
unusual for one vehicle — bytes that are not a plain run of frame sets (garbage, a split frame,
a re-sent set, a set without its ``ODOMETRY``), the end of a link or an error, a cascade input
the compiled law hands to its reference, controls out of range, a short write — goes back to
Python with the link state exported into the vehicle's :class:`.HilClient`, the reference's own
code does it, and the state is adopted back. Nothing changes a byte on the wire or a number in
the telemetry (the tests fly both side by side).

**Real time** (:meth:`CompiledTeam.fly_realtime`) flies :func:`.team_flight._fly_realtime`: the
compiled call only reads and completes the frame sets; Python plans for the latest time among
them and the call answers every waiting set at once.

**Step hooks** (the ground-station links) that take plain floats (``step_values``, see
:data:`.team_flight.StepHook`) are called after each compiled call, for the vehicles it
answered, in the order it answered them, with the same 13 + 11 floats the Python loop hands
them. A hook with ``commands_served`` (a count of the ground-station datagrams it served) may
have changed a cascade's gains: the compiled cascades take their constants again when it moves.

Used for runs whose vehicles all fly compiled cascades on ground truth or ``HIL_STATE_QUATERNION``
with no object hooks (:func:`usable`): object hooks, the estimator, lockstep runs with
ground-station links and ``QUADCOSIM_NATIVE=0`` keep the Python loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from quadcosim.controller.autopilot.fleet_link import FleetLink, RunEnded
from quadcosim.controller.autopilot.hil_client import _RECV_SIZE, LinkClosed
from quadcosim.controller.laws.native import CompiledCascade
from quadcosim.core.link import fast, messages

_team = fast.load_native("quadcosim.controller.autopilot._team", "team step") if fast.NATIVE else None
#: True when :class:`CompiledTeam` can fly
NATIVE = _team is not None

# what the compiled call hands back (native/team_module.c, K_*)
K_READ, K_FEED, K_ANSWER, K_CONTROLS, K_SEND, K_LOCKSTEP = range(6)

#: team steps between two handovers of the control rows to the spools
ROWS_EVERY = 256


def usable(step) -> bool:
    """Whether :class:`CompiledTeam` flies ``step`` (a :class:`.team_flight.TeamStep`): the
    compiled team step is built, the run has no object hooks (plain-float hooks are fine) and
    flies on ground truth (no estimator), every cascade is compiled and every control log
    decimates alike."""
    if not NATIVE or step.hooks or step.estimating:
        return False
    if step.lockstep and step.value_hooks:
        # lockstep with ground stations keeps the Python loop's pace: their streams and
        # set-points come on the wall clock while the failsafes (offboard loss, manual control
        # loss, COM_DISARM_PRFLT) count simulation time, which the compiled loop makes run
        # several times faster than a ground station can follow
        return False
    if not all(type(c) is CompiledCascade for c in step.cascades):
        return False
    logs = step.logs
    return all(lg.every == logs[0].every and lg.dt_usec == logs[0].dt_usec and lg.columns == logs[0].columns for lg in logs)


class Rows:
    """The planner's references of a step as an (n, 11) array, read as rows of floats by the
    Python paths (the fallbacks take ``refs[i]``)."""

    __slots__ = ("array",)

    def __init__(self, array) -> None:
        self.array = array

    def __getitem__(self, i: int) -> tuple[float, ...]:
        return tuple(self.array[i].tolist())

    def __len__(self) -> int:
        return len(self.array)


class CompiledTeam:
    """The compiled team step of a :class:`.team_flight.TeamStep` over a :class:`.FleetLink`.

    Parameters
    ----------
    step : TeamStep
        The team's work (clients, cascades, planner, logs, timing); :func:`usable` must hold.
    fleet : FleetLink
        The connected links and their waits.
    grace_usec : int
        Simulation time [µs] after which a link the gateway closed is the end, not a failure.
    """

    def __init__(self, step, fleet: FleetLink, grace_usec: int) -> None:
        self.step = step
        self.fleet = fleet
        self.clients = step.clients
        self.grace_usec = grace_usec
        on, off = messages.autopilot_heartbeat(True), messages.autopilot_heartbeat(False)
        if (on.custom_mode, on.type, on.autopilot, on.system_status, on.mavlink_version) != \
                (off.custom_mode, off.type, off.autopilot, off.system_status, off.mavlink_version):  # fmt: skip
            raise ValueError("the autopilot heartbeat differs in more than base_mode when disarmed")
        spec = []
        for i, (c, cascade) in enumerate(zip(step.clients, step.cascades)):
            if cascade._constants_changed():
                cascade._refresh_constants()
            g = c._geo
            spec.append((c.sysid, c.encoder, cascade._core, (g.lat, g.lon, g.alt, g.rn, g.re), c.odometry, step.omega_max[i]))
        log0 = step.logs[0]
        self.core = _team.Team(spec, step.dt, log0.dt_usec, log0.every, step.lockstep,
                               (on.custom_mode, on.type, on.autopilot, on.base_mode, off.base_mode, on.system_status,
                                on.mavlink_version))  # fmt: skip
        for i, c in enumerate(self.clients):
            self.core.adopt(i, *c.link_state())
        self.t_us = -1
        self._steps = 0
        step.array_refs = True
        self.hooks = step.value_hooks
        self.core.track_answers = bool(self.hooks)
        owners = [getattr(h, "__self__", None) for h in self.hooks]
        #: the hooks that count the ground-station datagrams they served (gains may change)
        self._commanders = [o for o in owners if hasattr(o, "commands_served")]
        self._served = self._commands_served()

    # -- the loop -----------------------------------------------------------------------------

    def fly(self, leader: int, dt_usec: int, end_usec: int, stop: Callable[[], bool] | None) -> None:
        """:func:`.team_flight._fly_lockstep`: each step's planner once the leader's set of that
        time is in, every vehicle answered as soon as its own set is in, a step begun only when
        every vehicle has been answered for the one before.

        Raises
        ------
        RuntimeError
            A frame set is not of the step being answered (names the vehicle and both times).
        LinkClosed, TimeoutError
            As :meth:`.FleetLink.arrivals`.
        """
        core, n = self.core, len(self.clients)
        t_us = None
        while True:
            if stop is not None and stop():
                return
            while not core.fresh(leader):
                self._wait()
            lead_us = core.time_usec(leader)
            t_us = lead_us if t_us is None else t_us + dt_usec
            if lead_us != t_us:
                raise RuntimeError(f"lockstep broken: {self.clients[leader].name} is at t = {lead_us * 1e-6:.6f} s, "
                                   f"the team at {t_us / 1e6:.6f} s")  # fmt: skip
            self.t_us = t_us
            self._plan(t_us)
            self._serve(None)
            while core.answered < n:
                self._wait()
            if self._end_of_step(t_us, end_usec):
                return

    def fly_realtime(self, leader: int, end_usec: int, stop: Callable[[], bool] | None) -> None:
        """:func:`.team_flight._fly_realtime`: every waiting frame set answered as soon as it is
        in (those that came together, together), the planner run for the latest time among them
        with the latest state of the others (once every vehicle has sent one); a time planned
        already is planned again only for a fresh state of the leader."""
        core, n = self.core, len(self.clients)
        plan_us = -1
        while True:
            if stop is not None and stop():
                return
            try:
                fresh, have, latest = core.counts()
                while fresh == 0 or (have < n and fresh < n):
                    self._wait()
                    fresh, have, latest = core.counts()
            except RunEnded:
                return
            if latest > plan_us or core.fresh(leader):
                plan_us = max(plan_us, latest)
                self.t_us = plan_us
                self._plan(plan_us)
            a = time.perf_counter()
            odd = core.answer_fresh()
            self.step.timing.team += time.perf_counter() - a
            for i, kind, what in odd:
                self._python(i, kind, what)
            self._call_hooks()
            if self._end_of_step(plan_us, end_usec):
                return

    def _end_of_step(self, t_us: int, end_usec: int) -> bool:
        """Count a step answered (the rows to the spools every :data:`ROWS_EVERY`); whether it
        was the run's last, at ``t_us`` [µs] against ``end_usec``."""
        self._steps += 1
        if self._steps % ROWS_EVERY == 0:
            self.hand_rows()
        return t_us >= end_usec

    def _commands_served(self) -> int:
        return sum(o.commands_served for o in self._commanders)

    def _call_hooks(self) -> None:
        """The plain-float hooks for the vehicles the compiled call answered since the last call;
        the compiled cascades' constants again when a ground station may have changed them."""
        if not self.hooks:
            return
        step = self.step
        a = time.perf_counter()
        armed, mode = step.armed, step.mode
        for i, s, v in self.core.take_answered():
            for hook in self.hooks:
                hook(i, s, v, armed[i], mode)
        if self._commanders:
            served = self._commands_served()
            if served != self._served:
                self._served = served
                for cascade in step.cascades:
                    if cascade._constants_changed():
                        cascade._refresh_constants()
        step.timing.io += time.perf_counter() - a

    def _plan(self, t_us: int) -> None:
        step, core = self.step, self.core
        leader = step.planner.leader
        step.plan(t_us, leader_values=core.values(leader) if step.planner.senses_leader else None)
        refs = step.refs
        core.set_step(t_us, refs.array if isinstance(refs, Rows) else refs, step.armed,
                      step.logs[0].mode_value(step.mode))  # fmt: skip

    def _serve(self, events) -> None:
        a = time.perf_counter()
        odd = self.core.serve(events)
        self.step.timing.team += time.perf_counter() - a
        while odd:
            read = False
            for i, kind, what in odd:
                self._python(i, kind, what)
                read = read or kind in (K_READ, K_FEED)
            # a set the reference read may be the step's: answer it
            odd = self.core.serve(None) if read else ()
        self._call_hooks()

    def _wait(self) -> None:
        """Wait for the next ready links and serve them (:meth:`.FleetLink._arrivals`' waits)."""
        fleet = self.fleet
        limit = fleet.frame_timeout
        entered = time.monotonic()
        while True:
            if not fleet.by_fd:
                clients = self.clients
                if fleet.end_grace_usec is not None and all(self.core.time_usec(i) >= fleet.end_grace_usec
                                                            for i in range(len(clients))):  # fmt: skip
                    raise RunEnded("every gateway ended its run")
                raise LinkClosed(f"every gateway closed its HIL link (t = {self.core.time_usec(0) * 1e-6:.3f} s)")
            p0 = time.monotonic()
            waited = p0 - entered
            if waited > limit:
                missing = ", ".join(self.clients[i].name for i in self.core.unanswered() if not self.core.fresh(i))
                raise TimeoutError(f"no sensor frames from {missing} for {limit:g} s (t = {self.core.time_usec(0) * 1e-6:.3f} s)")
            events = fleet.waiter.poll(min(100.0, (limit - waited) * 1000.0 + 1.0))
            fleet.wait_time += time.monotonic() - p0
            if events:
                self._serve(events)
                return

    # -- what goes back to Python ---------------------------------------------------------------

    def _python(self, i: int, kind: int, what) -> None:
        """Vehicle ``i``'s unusual case, by the reference's own code on its exported state."""
        core, step = self.core, self.step
        c = self.clients[i]
        c.set_link_state(core.export(i))
        rows = core.take_rows_of(i)
        if rows:
            step.logs[i].add_rows(rows)
        try:
            if kind in (K_READ, K_FEED):
                self._read(i, what if kind == K_FEED else None)
            elif kind == K_ANSWER:
                step.answer(i)
            elif kind == K_CONTROLS:
                self._guard(c, lambda: c.send_rotor_speeds(what[7], what[8], what[9], what[10], step.omega_max[i],
                                                           armed=step.armed[i], lockstep=step.lockstep))  # fmt: skip
                self._row(i, what)
            elif kind == K_SEND:
                rest, v = what
                self._guard(c, lambda: c._send(rest))
                self._row(i, v)
            elif kind == K_LOCKSTEP:
                raise RuntimeError(f"lockstep broken: {c.name} is at t = {c.t:.6f} s, the team at {self.t_us / 1e6:.6f} s")
        finally:
            core.adopt(i, *c.link_state())

    def _guard(self, c, send: Callable[[], None]) -> None:
        try:
            send()
        except LinkClosed:
            if c.time_usec < self.grace_usec:
                raise

    def _row(self, i: int, v) -> None:
        step = self.step
        ref = step.refs[i]
        step.logs[i].write_values(self.clients[i].time_usec, ref[0], ref[1], ref[2], v, step.mode)

    def _read(self, i: int, data: bytes | None) -> None:
        """The body of :meth:`.FleetLink._arrivals` for one ready link (``data``: bytes read already)."""
        fleet = self.fleet
        c = self.clients[i]
        fd = c.fileno()
        try:
            got = False
            if data is not None:
                got = c.feed(data)
            if data is None or len(data) >= _RECV_SIZE:
                try:
                    got = c.receive() or got
                except LinkClosed:
                    if not got:
                        raise
                    # the set came first: it is delivered, the close is seen (the link is closed)
                    fleet.poller.unregister(fd)
                    fleet.by_fd.pop(fd, None)
            if got:
                c.answer_repeat()
        except LinkClosed:
            if fd in fleet.by_fd:
                fleet.poller.unregister(fd)
                del fleet.by_fd[fd]
            if not c.fresh and (fleet.end_grace_usec is None or c.time_usec < fleet.end_grace_usec):
                raise

    # -- the end --------------------------------------------------------------------------------

    def hand_rows(self) -> None:
        """Hand the control rows kept in the compiled step to the vehicles' logs."""
        logs = self.step.logs
        for i, data in self.core.take_rows():
            logs[i].add_rows(data)

    def finish(self) -> None:
        """Rows to the logs and the link state (counters included) back into the clients."""
        self.hand_rows()
        for i, c in enumerate(self.clients):
            c.set_link_state(self.core.export(i))
