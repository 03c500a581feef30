"""The gateway's network loop: one TCP server per vehicle, one poll loop per process.

Vehicle ``N`` listens on ``bind:4560 + N + port_offset``; the autopilot is the client. One
process may serve several vehicles (a single ``poll`` over every socket); each vehicle keeps
its own link and, in lockstep, its own pace.

Lockstep
    A vehicle sends its sensor frames stamped with simulation time as soon as an autopilot
    connects, steps the plant by ``dt`` only after the answer to those frames, and sends the
    next ones at once. Unanswered frames are re-sent after ``resend_after`` seconds (garbage
    can swallow an answer); after ``give_up_after`` seconds without progress the run ends with
    :class:`AutopilotTimeout`, naming the vehicle and what it waited for.
Real time
    Every vehicle steps when the wall clock says so (``dt / speed`` wall seconds a step, from
    the moment every vehicle's autopilot has connected once) on its latest command; if no
    valid answer came for ``hold_time`` seconds the motors are cut (and it says so) until
    answers resume. A control channel (``control_fd``, see :mod:`.control`) pauses, resumes
    and changes the speed while it runs.
Idle work
    Telemetry rows are held as numbers and formatted into the CSV a couple of rows at a time
    whenever no autopilot is waiting (or when the batch is full, and at exit), so the
    formatting does not sit between an answer and the next frames.
Compiled step
    With the compiled paths (:mod:`.native`; ``QUADCOSIM_NATIVE=0`` keeps the Python reference)
    one call serves a poll's events for every vehicle: the usual answers read and applied, the
    plants stepped, the frames sent; what it leaves (connections, hang-ups, unusual bytes, a
    full socket) is served here as before. Waits spin only while it pays, and never in real
    time (:class:`quadcosim.core.waiting.Waiter`); in real time the answers are read at each
    step's deadline, so they wake nobody.

An autopilot that disconnects is waited for: the next one to connect gets the current sensor
frames and the run goes on. A second connection replaces the first. Output that the autopilot
does not read is queued up to one frame set; beyond that new frames are dropped and counted.

Ready signal
    When every vehicle listens, :func:`serve` calls ``on_ready(info)`` and, if the config has
    ``ready_file``, writes ``info`` there as JSON (atomically: written to a temporary name, then
    renamed), where ``info = {"event": "ready", "pid": …, "mode": …, "vehicles": [{"instance",
    "sysid", "name", "host", "port"}, …]}``. The ``quadcosim gateway`` command also prints it
    on stdout as one line ``QUADCOSIM_GATEWAY_READY {json}``.
Exit
    Counters of every vehicle are logged (and written to ``summary_file`` as JSON) on every
    exit, including errors. Autopilot connections are closed gracefully: queued frames sent,
    our side shut down, the autopilot's unread bytes drained until it closes (at most
    ``_CLOSE_DRAIN`` s), then closed, so the connection ends without a reset.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

from quadcosim.core import waiting

from .config import GatewayConfig
from .control import ControlError, LineBuffer, RealTimeControl
from .native import make_fleet, make_vehicle_sim
from .vehicle import VehicleSim

log = logging.getLogger(__name__)

_POLL_CAP = 0.1  # s: longest poll, so a stop request is seen promptly
_CHECK_PERIOD = 0.005  # s wall: lockstep re-sends and time-outs are checked this often at most
_RECV_SIZE = 1 << 16
_CLOSE_DRAIN = 1.0  # s wall: at exit, wait this long at most for autopilots to close their end
#: A vehicle keeps its autopilot: a connection arriving while one is attached is refused once
#: the attached one has sent a valid message, else held (at most _MAX_HELD) until the attached
#: one closes or has stayed silent for _SILENT_AFTER wall seconds since it connected.
_MAX_HELD = 4
_SILENT_AFTER = 1.0  # s wall
#: late real-time steps the summary lists (index, lateness); the count covers every one
LATE_STEPS_KEPT = 20


class GatewayError(RuntimeError):
    """The gateway cannot go on (the message says which vehicle and why)."""


class AutopilotTimeout(GatewayError):
    """No autopilot connected, or none answered, within the configured time-out."""


class _Link:
    """One vehicle's socket state."""

    __slots__ = ("sim", "listener", "client", "outbox", "last_send", "last_progress", "connected_once", "done", "sent_step",
                 "dropped_sends", "end_step", "held", "client_since", "client_valid0", "refused_connections",
                 "held_connections", "silent_dropped", "index")  # fmt: skip

    def __init__(self, sim: VehicleSim, listener: socket.socket, end_time: float | None, index: int = 0) -> None:
        self.sim = sim
        self.index = index  # in the server's links
        #: first step index at the end time (None: no end), see end_step
        self.end_step = end_step(end_time, sim.dt, sim.dt_usec)
        self.listener = listener
        self.client: socket.socket | None = None
        self.outbox = b""
        self.last_send = 0.0
        self.last_progress = time.monotonic()
        self.connected_once = False
        self.done = False
        self.sent_step = -1
        self.dropped_sends = 0
        #: connections waiting while the attached autopilot has not yet proved itself
        self.held: list[tuple[socket.socket, tuple]] = []
        self.client_since = 0.0
        self.client_valid0 = 0
        self.refused_connections = 0
        self.held_connections = 0
        self.silent_dropped = 0

    def valid_messages(self) -> int:
        """How many valid messages the vehicle has received from autopilots so far."""
        c = self.sim.counters
        return (c["actuator_accepted"] + c["heartbeats_received"] + c["stale_answers"] + c["future_answers"]
                + c["duplicate_answers"])  # fmt: skip

    def client_answered(self) -> bool:
        """Whether the attached autopilot has sent a valid message since it connected."""
        return self.valid_messages() > self.client_valid0


class _CoreLinkField:
    """A field of :class:`_NativeLink` kept in its vehicle's compiled Core (the Fleet reads it)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __get__(self, obj, owner=None):  # noqa: ANN001
        return self if obj is None else getattr(obj.sim._core, self.name)

    def __set__(self, obj, value) -> None:  # noqa: ANN001
        setattr(obj.sim._core, self.name, value)


class _NativeLink(_Link):
    """A :class:`_Link` whose per-step fields live in its vehicle's Core, so that the compiled
    Fleet serves it (see :mod:`.native`)."""

    __slots__ = ("_outbox",)
    last_send = _CoreLinkField("last_send")
    last_progress = _CoreLinkField("last_progress")
    sent_step = _CoreLinkField("sent_step")
    done = _CoreLinkField("done")

    def __init__(self, sim: VehicleSim, listener: socket.socket, end_time: float | None, index: int = 0) -> None:
        self._outbox = b""
        super().__init__(sim, listener, end_time, index)
        sim._core.end_step = -1 if self.end_step is None else self.end_step

    @property
    def outbox(self) -> bytes:
        return self._outbox

    @outbox.setter
    def outbox(self, data: bytes) -> None:
        self._outbox = data
        self.sim._core.outbox_empty = not data


def end_step(end_time: float | None, dt: float, dt_usec: int) -> int | None:
    """The first step index ``k`` whose time reaches ``end_time`` [s] to within half a step
    ``dt`` [s] (= ``dt_usec`` [µs]); None when there is no end time.

    The time of step ``k`` is computed as :attr:`VehicleSim.t` computes it, so the run ends at
    the same step as comparing times after every step would (``t`` grows with ``k``)."""
    if end_time is None:
        return None
    limit = end_time - 0.5 * dt

    def reached(k: int) -> bool:
        return k * dt_usec * 1e-6 >= limit  # VehicleSim.t of step k

    k = max(0, int(limit / dt) - 2)
    while not reached(k):
        k += 1
    while k > 0 and reached(k - 1):
        k -= 1
    return k


def _bind(host: str, port: int) -> socket.socket:
    """A TCP socket bound to ``host:port``, not yet listening (see :func:`_listen_on`)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((host, port))
    except OSError as exc:
        s.close()
        hint = " (another gateway or run is using it; choose another --port-offset)" if exc.errno == errno.EADDRINUSE else ""
        raise GatewayError(f"cannot listen on {host}:{port}: {exc.strerror}{hint}") from exc
    return s


def _listen_on(s: socket.socket) -> None:
    """Start listening on a socket :func:`_bind` bound. Every vehicle's port is bound before any
    listens: an autopilot connecting to the first vehicle takes an ephemeral local port, which
    could otherwise be a later vehicle's port, not yet bound."""
    s.listen(64)  # a burst of stray connections is accepted (and refused) instead of filling the backlog
    s.setblocking(False)


def _write_json_atomic(path: Path, data: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, path)


class _Server:
    def __init__(self, config: GatewayConfig, fmu_path: Path, stop: threading.Event | None,
                 control_fd: int | None = None, on_control: Callable[[dict], None] | None = None) -> None:  # fmt: skip
        self.config = config
        self.stop = stop or threading.Event()
        self.links: list[_Link] = []
        self.poller = waiting.make_poller()
        #: lockstep waits spin while it pays (quadcosim.core.waiting); real time never spins
        self.waiter = waiting.Waiter(self.poller, config.spin_wait if config.mode == "lockstep" else 0.0)
        #: what a client socket is polled for: its bytes in lockstep; in real time nothing but a
        #: hang-up (its answers are read at each step's deadline, so they wake nobody)
        self._client_mask = select.POLLIN if config.mode == "lockstep" else 0
        self.fds: dict[int, tuple[str, _Link | None]] = {}
        self._clients: dict[int, _Link] = {}  # the "client" entries of fds, by descriptor
        #: the links holding connections behind their attached one (looked at every loop, so not all links)
        self._holding: set[_Link] = set()
        self.started = time.monotonic()
        self.control = RealTimeControl(config.speed)
        #: real time: steps taken more than one period after they were due, and the latest [s wall]
        self.late_steps = 0
        self.max_late = 0.0
        #: the first LATE_STEPS_KEPT late steps: (step index, how late [s]), for the summary
        self.late_at: list[tuple[int, float]] = []
        self.on_control = on_control
        self.control_fd = control_fd
        self._lines = LineBuffer()
        if control_fd is not None:
            self.fds[control_fd] = ("control", None)
            self.poller.register(control_fd, select.POLLIN)
        #: the compiled step of every vehicle (None: the reference's Python loop), see .native
        self.fleet = None
        try:
            sims = []
            for v in config.vehicles:
                sim = make_vehicle_sim(v, config, fmu_path)
                sims.append(sim)
                try:
                    listener = _bind(config.bind, v.port(config.port_offset))
                except BaseException:
                    sim.close()
                    raise
                kind = _NativeLink if hasattr(sim, "_core") else _Link
                link = kind(sim, listener, config.end_time, len(self.links))
                self.links.append(link)
                self._register(listener, "listen", link, select.POLLIN)
            for link in self.links:
                _listen_on(link.listener)
            self.fleet = make_fleet(sims)
        except BaseException:
            self.close()
            raise

    # -- sockets -----------------------------------------------------------------------------

    def _register(self, sock: socket.socket, kind: str, link: _Link, mask: int) -> None:
        self.fds[sock.fileno()] = (kind, link)
        if kind == "client":
            self._clients[sock.fileno()] = link
        self.poller.register(sock.fileno(), mask)

    def _drop_client(self, link: _Link, why: str) -> None:
        sock, link.client = link.client, None
        if sock is None:
            return
        fd = sock.fileno()
        self.fds.pop(fd, None)
        self._clients.pop(fd, None)
        try:
            self.poller.unregister(fd)
        except (KeyError, ValueError):
            pass
        sock.close()
        if self.fleet is not None:
            self.fleet.set_fd(link.index, -1)
        link.outbox = b""
        link.sim.parser.reset()
        link.sim.counters["disconnects"] += 1
        link.last_progress = time.monotonic()
        if not link.done:
            log.warning("%s: autopilot %s at t = %.3f s; waiting for a new one", link.sim.label, why, link.sim.t)
        self._promote_held(link)

    def _accept(self, link: _Link) -> None:
        try:
            sock, addr = link.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        if link.client is not None:
            # the vehicle keeps its autopilot: a stray or second connection never replaces it
            if link.client_answered() or len(link.held) >= _MAX_HELD:
                sock.close()
                link.refused_connections += 1
                link.sim.warn("refused", f"refused a connection from {addr[0]}:{addr[1]}: the vehicle has its autopilot")
            else:
                link.held.append((sock, addr))
                link.held_connections += 1
                self._holding.add(link)
            return
        self._attach(link, sock, addr)

    def _promote_held(self, link: _Link) -> None:
        """Attach the first held connection that is still open (after the attached one went)."""
        while link.held and link.client is None:
            sock, addr = link.held.pop(0)
            try:
                sock.setblocking(False)
                closed = sock.recv(1, socket.MSG_PEEK) == b""
            except (BlockingIOError, InterruptedError):
                closed = False
            except OSError:
                closed = True
            if closed:
                sock.close()
                continue
            self._attach(link, sock, addr)
        if not link.held:
            self._holding.discard(link)

    def _drop_silent(self, now: float) -> None:
        """Drop an attached autopilot that has stayed silent while another connection waits."""
        for link in list(self._holding):
            if link.held and link.client is not None and not link.client_answered() \
                    and now - link.client_since > _SILENT_AFTER:
                link.silent_dropped += 1
                self._drop_client(link, f"silent for {_SILENT_AFTER:g} s while another connection waits")

    def _attach(self, link: _Link, sock: socket.socket, addr: tuple) -> None:
        """Make ``sock`` the vehicle's autopilot connection and start serving it."""
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        link.client = sock
        link.connected_once = True
        link.sim.counters["connections"] += 1
        link.last_progress = time.monotonic()
        link.client_since = link.last_progress
        link.client_valid0 = link.valid_messages()
        self._register(sock, "client", link, self._client_mask)
        if self.fleet is not None:
            self.fleet.set_fd(link.index, sock.fileno())
        log.info("%s: autopilot connected from %s:%d", link.sim.label, *addr)
        if link.done:
            return
        if self.config.mode == "lockstep":
            self._send_current(link)

    def _send(self, link: _Link, data: bytes, now: float | None = None) -> None:
        """Send ``data`` to the autopilot (or queue what the socket does not take); ``now`` is
        the monotonic time [s] of the event that sent it (read here when not given)."""
        sock = link.client
        if sock is None:
            return
        if link.outbox:
            self._flush(link)
            if link.outbox:
                link.dropped_sends += 1
                link.sim.warn("backlog", "autopilot is not reading; frames dropped")
                return
        try:
            n = sock.send(data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            self._drop_client(link, f"lost ({exc.strerror or exc})")
            return
        if n < len(data):
            link.outbox = data[n:]
            self.poller.modify(sock.fileno(), self._client_mask | select.POLLOUT)
        link.last_send = time.monotonic() if now is None else now

    def _flush(self, link: _Link) -> None:
        sock = link.client
        if sock is None or not link.outbox:
            return
        try:
            n = sock.send(link.outbox)
        except BlockingIOError:
            return
        except OSError as exc:
            self._drop_client(link, f"lost ({exc.strerror or exc})")
            return
        link.outbox = link.outbox[n:]
        if not link.outbox:
            self.poller.modify(sock.fileno(), self._client_mask)

    def _send_current(self, link: _Link) -> None:
        """Lockstep: the frames of the current step (built once; a repeat counts as a re-send)."""
        sim = link.sim
        if link.sent_step == sim.step_index:
            self._send(link, sim.resend())
        else:
            link.sent_step = sim.step_index
            self._send(link, sim.sensor_frames())

    def _readable_client(self, fd: int, event: int) -> _Link | None:
        """Serve one poll event: listeners and the control channel here, queued output flushed;
        the client link when it has bytes (or a hang-up) to read, else None."""
        entry = self.fds.get(fd)
        if entry is None:
            return None
        kind, link = entry
        if kind != "client":
            self._dispatch_other(kind, link)
            return None
        if event & select.POLLOUT:
            self._flush(link)
        if event & (select.POLLIN | select.POLLHUP | select.POLLERR):
            return link
        return None

    def _read(self, link: _Link, now: float) -> bool:
        """Receive what the autopilot sent; False when the connection closed."""
        try:
            data = link.client.recv(_RECV_SIZE)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError as exc:
            self._drop_client(link, f"lost ({exc.strerror or exc})")
            return False
        if not data:
            self._drop_client(link, "disconnected")
            return False
        if link.done:
            # Past the end time nothing more is flown or logged: whether a last answer arrives
            # before the other vehicles end is a matter of timing, and reruns must be identical.
            link.sim.counters["bytes_after_end"] += len(data)
            return True
        link.sim.receive(data, now)
        return True

    # -- control channel and idle work -----------------------------------------------------------

    def _read_control(self) -> None:
        """Apply the control lines that arrived (see :mod:`.control`); EOF closes the channel."""
        fd = self.control_fd
        try:
            data = os.read(fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            log.warning("control channel: read failed (%s); closed", exc.strerror or exc)
            data = b""
        if not data:
            self.fds.pop(fd, None)
            try:
                self.poller.unregister(fd)
            except (KeyError, ValueError):
                pass
            self.control_fd = None
            return
        for line in self._lines.feed(data):
            if self.config.mode != "realtime":
                log.warning("control: %r refused: pause, resume and speed act in real-time mode only", line.strip()[:60])
                continue
            try:
                command = self.control.apply(line)
            except ControlError as exc:
                log.warning("control: %s", exc)
                continue
            c = self.control
            t = self.links[0].sim.t if self.links else 0.0
            log.warning("real time: %s at t = %.3f s (speed x%g)", "paused" if c.paused else "running", t, c.speed)
            if self.on_control is not None:
                self.on_control({"event": "control", "command": command, "paused": c.paused, "speed": c.speed, "t": t})

    def _dispatch_other(self, kind: str, link: _Link | None) -> None:
        if kind == "listen":
            self._accept(link)
        elif kind == "control":
            self._read_control()

    # -- lockstep ------------------------------------------------------------------------------

    @staticmethod
    def _end_reached(link: _Link) -> bool:
        """True once the vehicle has reached the end time (nothing more is flown)."""
        return link.end_step is not None and link.sim.step_index >= link.end_step

    def run_lockstep(self) -> None:
        cfg = self.config
        links = self.links
        for link in links:
            link.done = self._end_reached(link)
        running = sum(not link.done for link in links)
        # Re-sends and time-outs are checked every `period` of wall time, not after every event:
        # with many vehicles a pass over all links per answer would cost more than the answers.
        period = min(cfg.resend_after / 4.0, _CHECK_PERIOD)
        next_check = 0.0
        clients = self._clients
        clock = time.monotonic
        wait = self.waiter.poll
        fleet = self.fleet
        while running and not self.stop.is_set():
            now = clock()
            if now >= next_check:
                self._lockstep_timeouts()
                self._drain_rows()
                next_check = now + period
            events = wait((next_check - now) * 1000.0)
            if fleet is not None:
                # every vehicle's usual answer, step, frames and send in one compiled call; the rest here
                slow, newly_done = fleet.service(events, now)
                running -= newly_done
                for item in slow:
                    running -= self._serve_slow(item, now)
                continue
            for fd, event in events:
                # The usual event, an autopilot's bytes and nothing else, goes straight to _read.
                link = clients.get(fd) if event == select.POLLIN else None
                if link is None:
                    link = self._readable_client(fd, event)
                    if link is None:
                        continue
                now = clock()
                if not self._read(link, now) or link.done:
                    continue
                sim = link.sim
                if sim.answered:
                    sim.step()
                    link.last_progress = now
                    link.sent_step = sim.step_index
                    self._send(link, sim.sensor_frames(), now)
                    end = link.end_step
                    if end is not None and sim.step_index >= end:  # _end_reached(link)
                        link.done = True
                        running -= 1

    def _serve_event(self, fd: int, event: int, now: float) -> int:
        """One poll event served by the Python loop (what the compiled Fleet leaves to it);
        returns 1 when it ended its vehicle's flight (lockstep)."""
        link = self._readable_client(fd, event)
        if link is None or not self._read(link, now) or link.done:
            return 0
        sim = link.sim
        if self.config.mode != "lockstep" or not sim.answered:
            return 0
        sim.step()
        link.last_progress = now
        link.sent_step = sim.step_index
        self._send(link, sim.sensor_frames(), now)
        if self._end_reached(link):
            link.done = True
            return 1
        return 0

    def _serve_slow(self, item: tuple, now: float) -> int:
        """What the compiled Fleet leaves to Python: ``(kind, …)`` (see native/gateway_module.c);
        returns how many vehicles it ended (lockstep)."""
        kind = item[0]
        if kind == "event":
            return self._serve_event(item[1], item[2], now)
        link = self.links[item[1]]
        if kind == "closed":
            self._drop_client(link, "disconnected" if item[2] == 0 else f"lost ({os.strerror(item[2])})")
        elif kind == "send_error":
            self._drop_client(link, f"lost ({os.strerror(item[2])})")
        elif kind == "outbox":
            if link.client is not None:
                link.outbox = item[2]
                self.poller.modify(link.client.fileno(), self._client_mask | select.POLLOUT)
        elif kind == "send":
            self._send(link, item[2], now)
        elif kind == "after_end":
            link.sim.counters["bytes_after_end"] += len(item[2])
        return 0

    def _drain_rows(self) -> None:
        """Move the telemetry rows the compiled step made into the vehicles' spools."""
        if self.fleet is not None:
            for link in self.links:
                link.sim.drain_rows()

    def _lockstep_timeouts(self) -> None:
        cfg = self.config
        now = time.monotonic()
        self._drop_silent(now)
        for link in self.links:
            if link.done:
                continue
            sim = link.sim
            if link.client is not None and now - link.last_send >= cfg.resend_after:
                self._send_current(link)
            if not link.connected_once:
                if cfg.connect_timeout > 0 and now - self.started > cfg.connect_timeout:
                    raise AutopilotTimeout(
                        f"{sim.label}: no autopilot connected to {cfg.bind}:{sim.vehicle.port(cfg.port_offset)} "
                        f"within connect_timeout = {cfg.connect_timeout:g} s"
                    )
            elif now - link.last_progress > cfg.give_up_after:
                waiting = (
                    f"an answer to the sensor frame of time_usec {sim.time_usec}"
                    if link.client is not None
                    else "an autopilot to reconnect"
                )
                raise AutopilotTimeout(
                    f"{sim.label}: waited {cfg.give_up_after:g} s (give_up_after) at t = {sim.t:.3f} s for {waiting}; "
                    f"{sim.counters['resends']} re-sends, parser {sim.parser.counters.as_dict()}"
                )

    # -- real time -----------------------------------------------------------------------------

    def run_realtime(self) -> None:
        cfg = self.config
        ctl = self.control
        poll = self.poller.poll
        fds = self.fds
        # Wait until every vehicle's autopilot has connected once, then start the clock.
        while not self.stop.is_set() and not all(link.connected_once for link in self.links):
            for fd, _ev in poll(_POLL_CAP * 1000.0):
                entry = fds.get(fd)
                if entry is None:
                    continue
                if entry[0] != "client":
                    self._dispatch_other(*entry)
                else:
                    self._read(entry[1], time.monotonic())
            self._drop_silent(time.monotonic())
            if cfg.connect_timeout > 0 and time.monotonic() - self.started > cfg.connect_timeout:
                missing = [link.sim.label for link in self.links if not link.connected_once]
                raise AutopilotTimeout(f"no autopilot connected within connect_timeout = {cfg.connect_timeout:g} s: {', '.join(missing)}")
        # Step k + 1 is due at anchor + (k + 1 - anchor_k) * period; a command re-anchors at the
        # step reached, so speed changes and pauses never make the clock jump or catch up.
        version = ctl.version
        period = cfg.dt / ctl.speed
        anchor = time.monotonic()
        anchor_k = 0
        paused = ctl.paused
        for link in self.links:
            link.sim.last_command_wall = anchor
            self._send(link, link.sim.sensor_frames())
        k = 0
        links = self.links
        # the compiled vehicles' Cores: their per-step fields read directly (no Python descriptor
        # per link and step, see _NativeLink)
        cores = [link.sim._core for link in links] if self.fleet is not None else None
        hold_time = cfg.hold_time
        while not self.stop.is_set():
            if all(c.done for c in cores) if cores is not None else all(link.done for link in links):
                return
            now = time.monotonic()
            if ctl.version != version:
                version = ctl.version
                period = cfg.dt / ctl.speed
                anchor, anchor_k = now, k
                if paused and not ctl.paused:
                    for link in self.links:  # the autopilot could not answer frames that were not sent
                        link.sim.last_command_wall = now
                paused = ctl.paused
            deadline = anchor + (k + 1 - anchor_k) * period
            if paused:
                timeout = _POLL_CAP
            else:
                timeout = min(_POLL_CAP, max(0.0, deadline - now))
            for fd, event in poll(timeout * 1000.0):
                link = self._readable_client(fd, event)  # hang-ups, connections, control lines
                if link is not None and link.client is not None:
                    self._read(link, time.monotonic())
            now = time.monotonic()
            if self._holding:
                self._drop_silent(now)
            if paused or ctl.version != version or now < deadline:
                continue
            # The step is due: the answers that came since the last one (they woke nobody),
            # then every vehicle's step, then the frames, sent in one burst so the autopilots
            # find them together.
            late = now - deadline
            if late > self.max_late:
                self.max_late = late
            if late > period:
                self.late_steps += 1
                if len(self.late_at) < LATE_STEPS_KEPT:
                    self.late_at.append((k, round(late, 6)))
            if self.fleet is not None:
                for item in self.fleet.read_all(now):
                    self._serve_slow(item, now)
                for link, core in zip(links, cores):
                    if not core.done and now - core.last_command_wall > hold_time:
                        link.sim.cut_motors()
                for item in self.fleet.step_all(now):
                    self._serve_slow(item, now)
                k += 1
                if k % 64 == 0:
                    self._drain_rows()
                behind = now - (anchor + (k - anchor_k) * period)
                if behind > 0.25:
                    anchor, anchor_k = now, k
                    log.warning("real time: %.3f s behind the wall clock at step %d; the clock is re-based (speed too high for this machine?)", behind, k)
                continue
            for link in self.links:
                if link.client is not None:
                    self._read(link, now)
            frames = []
            for link in self.links:
                if link.done:
                    continue
                sim = link.sim
                if now - sim.last_command_wall > cfg.hold_time:
                    sim.cut_motors()
                sim.step()
                frames.append((link, sim.sensor_frames()))
                if self._end_reached(link):
                    link.done = True
            for link, data in frames:
                self._send(link, data, now)
            k += 1
            behind = now - (anchor + (k - anchor_k) * period)
            if behind > 0.25:
                # More than a quarter second behind the wall clock: drop the backlog, do not race.
                anchor, anchor_k = now, k
                log.warning("real time: %.3f s behind the wall clock at step %d; the clock is re-based (speed too high for this machine?)", behind, k)

    # -- end -----------------------------------------------------------------------------------

    def ready_info(self) -> dict:
        cfg = self.config
        return {
            "event": "ready",
            "pid": os.getpid(),
            "mode": cfg.mode,
            "vehicles": [
                {"instance": link.sim.vehicle.instance, "sysid": link.sim.sysid, "name": link.sim.vehicle.name,
                 "host": cfg.bind, "port": link.sim.vehicle.port(cfg.port_offset)}
                for link in self.links
            ],
        }  # fmt: skip

    def summary(self) -> dict:
        out = []
        for link in self.links:
            s = link.sim.summary()
            s["counters"]["dropped_sends"] = link.dropped_sends
            s["counters"]["refused_connections"] = link.refused_connections
            s["counters"]["held_connections"] = link.held_connections
            s["counters"]["silent_dropped"] = link.silent_dropped
            out.append(s)
        return {"mode": self.config.mode, "vehicles": out, "waiting": dict(self.waiter.counters),
                "realtime": {"late_steps": self.late_steps, "max_late_s": self.max_late,
                             "first_late": [{"step": k, "late_s": late} for k, late in self.late_at]}}

    def close(self) -> None:
        self._close_clients()
        for link in self.links:
            link.listener.close()
            link.sim.close()
        waiting.close_poller(self.poller)

    def _close_clients(self) -> None:
        """Close every autopilot connection gracefully.

        Closing a socket that still holds unread bytes (the autopilot's answer to the last
        frames) sends a reset, and the autopilot may lose frames it has not read yet. So: send
        what is queued, shut down our sending side (the autopilot reads everything, then end
        of file), read and discard until the autopilot closes its end (at most
        ``_CLOSE_DRAIN`` seconds), then close.
        """
        draining: dict[int, socket.socket] = {}
        self._holding.clear()
        for link in self.links:
            for held, _addr in link.held:
                held.close()
            link.held.clear()
            sock, link.client = link.client, None
            if sock is None:
                continue
            try:
                if link.outbox:
                    sock.settimeout(_CLOSE_DRAIN)
                    sock.sendall(link.outbox)
                    link.outbox = b""
                sock.shutdown(socket.SHUT_WR)
                sock.setblocking(False)
                draining[sock.fileno()] = sock
            except OSError:
                sock.close()
        if not draining:
            return
        poller = select.poll()
        for fd in draining:
            poller.register(fd, select.POLLIN)
        deadline = time.monotonic() + _CLOSE_DRAIN
        while draining:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            for fd, _event in poller.poll(left * 1000.0):
                sock = draining.get(fd)
                if sock is None:
                    continue
                try:
                    data = sock.recv(_RECV_SIZE)
                except (BlockingIOError, InterruptedError):
                    continue
                except OSError:
                    data = b""
                if not data:
                    poller.unregister(fd)
                    draining.pop(fd).close()
        for sock in draining.values():
            log.info("an autopilot did not close its end within %.1f s of the gateway's; closed", _CLOSE_DRAIN)
            sock.close()


def _log_summary(summary: dict) -> None:
    for v in summary["vehicles"]:
        c, p = v["counters"], v["parser"]
        errors = (
            p["bad_crc"] + p["truncated"] + p["unknown_id"] + p["bad_header"] + p["wrong_sysid"]
            + c["controls_clamped"] + c["controls_nonfinite"] + c["stale_answers"] + c["future_answers"]
            + c["dropped_sends"] + c["motor_cuts"]
        )  # fmt: skip
        level = logging.WARNING if errors else logging.INFO
        log.log(
            level,
            "vehicle %d (%s): t = %.3f s, %d steps, %d sensor frames (%d re-sent), %d actuator msgs (%d accepted, "
            "%d stale, %d future), %d heartbeats; dropped: %d bad CRC, %d truncated, %d unknown id, %d bad header, "
            "%d wrong sysid, %d bytes skipped; controls: %d clamped, %d non-finite, %d disarmed; %d motor cuts; "
            "%d connections, %d disconnects, %d sends dropped",
            v["instance"], v["name"], v["t"], c["steps"], c["sensor_frames"], c["resends"], c["actuator_received"],
            c["actuator_accepted"], c["stale_answers"], c["future_answers"], c["heartbeats_received"], p["bad_crc"],
            p["truncated"], p["unknown_id"], p["bad_header"], p["wrong_sysid"], p["bytes_skipped"],
            c["controls_clamped"], c["controls_nonfinite"], c["disarmed_answers"], c["motor_cuts"],
            c["connections"], c["disconnects"], c["dropped_sends"],
        )  # fmt: skip


def serve(
    config: GatewayConfig,
    fmu_path: str | Path | None = None,
    stop: threading.Event | None = None,
    on_ready: Callable[[dict], None] | None = None,
    control_fd: int | None = None,
    on_control: Callable[[dict], None] | None = None,
) -> dict:
    """Run the gateway until ``end_time``, a stop request, or an error; return the summary.

    Parameters
    ----------
    config : GatewayConfig
    fmu_path : path-like, optional
        Default: ``config.fmu``, else :func:`quadcosim.fmu.build.ensure_fmu`.
    stop : threading.Event, optional
        Set it (from another thread or a signal handler) to end the run cleanly.
    on_ready : callable, optional
        Called with the ready info once every vehicle listens.
    control_fd : int, optional
        A readable file descriptor (e.g. 0, standard input) of real-time control lines
        (``pause``, ``resume``, ``speed X``, ``status``; see :mod:`quadcosim.gateway.control`).
    on_control : callable, optional
        Called with ``{"event": "control", "command", "paused", "speed", "t"}`` after each
        applied control line.

    Returns
    -------
    dict
        ``{"mode", "vehicles": [{"instance", "sysid", "name", "t", "counters", "parser",
        "ignored_messages", "state"}]}`` — also logged, and written to ``summary_file``.

    Raises
    ------
    AutopilotTimeout
        An autopilot did not connect or answer in time (lockstep).
    GatewayError
        A port cannot be bound.
    quadcosim.gateway.plant.PlantError
        The FMU failed.
    """
    if fmu_path is None:
        fmu_path = config.fmu
    if fmu_path is None:
        from quadcosim.fmu.build import ensure_fmu

        fmu_path = ensure_fmu()
    server = _Server(config, Path(fmu_path), stop, control_fd, on_control)
    summary: dict = {}
    try:
        info = server.ready_info()
        if config.ready_file is not None:
            _write_json_atomic(config.ready_file, info)
        if on_ready is not None:
            on_ready(info)
        if config.mode == "lockstep":
            server.run_lockstep()
        else:
            server.run_realtime()
    finally:
        try:
            summary = server.summary()
        finally:
            server.close()
        _log_summary(summary)
        if config.summary_file is not None:
            _write_json_atomic(config.summary_file, summary)
    return summary
