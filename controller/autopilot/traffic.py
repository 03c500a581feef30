"""The moving obstacles' traffic: their ``GLOBAL_POSITION_INT`` broadcasts and the team's receiver.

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
import time

import numpy as np
from quadcosim.core.geo import Home
from quadcosim.core.link.framing import FrameParser
from quadcosim.core.link.messages import MSG_GLOBAL_POSITION_INT, decode_global_position_int

log = logging.getLogger(__name__)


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
        self.parser = FrameParser(accept_msgids=(MSG_GLOBAL_POSITION_INT,))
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
