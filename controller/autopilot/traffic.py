"""The moving obstacles' traffic: their ``GLOBAL_POSITION_INT`` broadcasts and the team's receiver.

Determinism: an obstacle broadcasts at the first of its control steps at or after each
multiple of the broadcast period ``P``, stamping ``time_boot_ms`` with its simulation time.
At team time ``t`` the receiver uses, for every obstacle, the latest broadcast stamped at or
before ``t`` — which it can compute from ``P`` and ``dt`` — and waits for exactly that one. So
the team sees the same reports on every run, however the processes are scheduled.

Reliability: UDP may drop a broadcast. While the team waits for one it asks the obstacle for it
again every :data:`REQUEST_EVERY` wall seconds (``COMMAND_LONG`` ``MAV_CMD_REQUEST_MESSAGE``,
param1 = 33, param2 = its ``time_boot_ms``), and the obstacle's :class:`TrafficBroadcaster`
sends it again from the broadcasts it keeps. In lockstep a broadcast still missing after
``broadcast_wait`` is an error that names the obstacle pilot (the gateways' give-up time is
longer, so the blame is right).

Authentication: each obstacle broadcasts from its own socket, bound to its ground-station port
(``18570 + i + offset``), which no other process on the host can bind while it flies. The
receiver takes a report only from that address and with that obstacle's system id; anything
else is counted (``forged``) and dropped, and the count is reported at the end of the flight.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import time

import numpy as np

from quadcosim.core import ports
from quadcosim.core.geo import Home
from quadcosim.core.link.framing import Encoder, FrameParser
from quadcosim.core.link.numbering import system_id
from quadcosim.core.link.messages import (
    MAV_CMD_REQUEST_MESSAGE, MSG_COMMAND_LONG, MSG_GLOBAL_POSITION_INT, decode_command_long, decode_global_position_int,
    encode_request_message,
)

log = logging.getLogger(__name__)

#: while the team waits for a broadcast it asks for it again this often [s wall]
REQUEST_EVERY = 0.2
#: broadcasts an obstacle keeps to answer such requests (at 10 Hz: the last 25 s)
HISTORY = 256


class TrafficBroadcaster:
    """One obstacle's broadcasts, sent from its own socket to the team's traffic port and sent
    again when the team asks for one it has not received.

    Parameters
    ----------
    sock : socket.socket
        UDP, bound to the obstacle's ground-station port (which identifies it to the team).
    traffic_addr : (host, port)
        The team's traffic port; requests are taken only from there.
    sysid : int
        The obstacle's system id.
    """

    def __init__(self, sock: socket.socket, traffic_addr: tuple[str, int], sysid: int) -> None:
        self.sock = sock
        self.sock.setblocking(False)
        self.traffic_addr = traffic_addr
        self.sysid = sysid
        self.history: dict[int, bytes] = {}
        self._parser = FrameParser(accept_msgids=(MSG_COMMAND_LONG,))
        self.resent = 0

    def remember(self, stamp_ms: int, frame: bytes) -> None:
        """Keep a broadcast (the last :data:`HISTORY`) to send again on request."""
        self.history[stamp_ms] = frame
        if len(self.history) > HISTORY:
            del self.history[next(iter(self.history))]

    def broadcast(self, stamp_ms: int, frame: bytes) -> None:
        """Send the ``GLOBAL_POSITION_INT`` frame stamped ``stamp_ms`` and keep it."""
        self.remember(stamp_ms, frame)
        try:
            self.sock.sendto(frame, self.traffic_addr)
        except OSError as exc:  # e.g. the team's port not listening yet (an ICMP error of a send before)
            log.debug("obstacle %d: broadcast %d ms not sent: %s", self.sysid, stamp_ms, exc)

    def serve_requests(self) -> None:
        """Answer the team's requests for broadcasts it missed; never blocks."""
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # an ICMP error of an earlier send
            if addr != self.traffic_addr:
                continue
            for f in self._parser.feed(data):
                cmd = decode_command_long(f.payload)
                if (cmd.command == MAV_CMD_REQUEST_MESSAGE and cmd.target_system == self.sysid
                        and int(cmd.params[0]) == MSG_GLOBAL_POSITION_INT):
                    frame = self.history.get(int(cmd.params[1]))
                    if frame is not None:
                        self.sock.sendto(frame, self.traffic_addr)
                        self.resent += 1
            self._parser.reset()  # a datagram is whole; nothing carries over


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
        self.names = {system_id(n_team + k): ob.name for k, ob in enumerate(scenario.moving_obstacles)}
        #: the only address each obstacle's reports are taken from: its own bound socket
        self.sources = {("127.0.0.1", ports.gcs_local_port(n_team + k, offset)): system_id(n_team + k)
                        for k in range(len(scenario.moving_obstacles))}  # fmt: skip
        self.address = {sysid: addr for addr, sysid in self.sources.items()}
        self.sysids = {name: sysid for sysid, name in self.names.items()}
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
        self.parser = FrameParser(accept_msgids=(MSG_GLOBAL_POSITION_INT,))
        #: name -> {time_boot_ms: position NED}
        self.reports: dict[str, dict[int, np.ndarray]] = {n: {} for n in self.period}
        self.late = 0
        self.datagrams = 0
        #: datagrams from another address, or reports with another system id than their socket's
        self.forged = 0
        self.requests = 0
        self._encoder = Encoder(1, 1)  # the team's requests go out as its leader's autopilot

    def counters(self) -> dict[str, int]:
        """What the receiver saw: datagrams, forged ones dropped, re-requests sent, late reports."""
        return {"datagrams": self.datagrams, "forged": self.forged, "requests": self.requests, "late": self.late}

    def close(self) -> None:
        self.sock.close()

    def drain(self) -> None:
        """Read every datagram waiting (garbage is counted by the parser and dropped)."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # an ICMP error of an earlier request
            self.datagrams += 1
            sysid = self.sources.get(addr)
            if sysid is None:
                self.forged += 1
                continue
            for frame in self.parser.feed(data):
                if frame.sysid != sysid:
                    self.forged += 1
                    continue
                ms, pos, _vel = decode_global_position_int(frame.payload, self.home)
                self.reports[self.names[sysid]][ms] = pos
            self.parser.reset()  # a datagram is whole; nothing carries over

    def request(self, name: str, stamp_ms: int) -> None:
        """Ask obstacle ``name`` to send its broadcast stamped ``stamp_ms`` again."""
        sysid = self.sysids[name]
        try:
            self.sock.sendto(encode_request_message(self._encoder, sysid, MSG_GLOBAL_POSITION_INT, stamp_ms),
                             self.address[sysid])  # fmt: skip
            self.requests += 1
        except OSError as exc:
            log.debug("request of %s's broadcast %d ms not sent: %s", name, stamp_ms, exc)

    def tracks_at(self, t_usec: int, wait: float = 20.0) -> dict[str, tuple[float, np.ndarray]]:
        """The report of every obstacle valid at team time ``t_usec``: name -> (t_report [s], NED [m]).

        Waits (up to ``wait`` wall seconds in all) for reports not yet received, asking for each
        again every :data:`REQUEST_EVERY`; with ``wait = 0`` (real time) it takes the latest
        report stamped at or before ``t_usec``.

        Raises
        ------
        TimeoutError
            A report is still missing after ``wait`` (lockstep): its obstacle pilot is not flying.
        """
        out: dict[str, tuple[float, np.ndarray]] = {}
        deadline = None
        self.drain()  # every step: datagrams must not pile up beyond the socket's buffer
        for name, period in self.period.items():
            want = broadcast_stamp_ms(t_usec, period, self.dt_usec)
            got = self.reports[name]
            next_request = time.monotonic() + REQUEST_EVERY
            while want not in got and wait > 0:
                self.drain()
                if want in got:
                    break
                now = time.monotonic()
                if deadline is None:
                    deadline = now + wait
                left = deadline - now
                if left <= 0:
                    self.late += 1
                    raise TimeoutError(f"no broadcast of moving obstacle {name} stamped {want} ms within {wait:g} s, "
                                       f"asked for {self.requests} time(s): is the obstacle pilot flying? "
                                       "(its log: .run/obstacle_pilot.log)")  # fmt: skip
                if now >= next_request:
                    self.request(name, want)  # lost, or the obstacle is behind: ask again
                    next_request = now + REQUEST_EVERY
                select.select([self.sock], [], [], min(left, next_request - now, 0.1))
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
