"""The HIL links of the team's vehicles, gathered together for the lockstep."""

from __future__ import annotations

import logging
import select
import time
from collections.abc import Sequence

from quadcosim.controller.autopilot.hil_client import HilClient, LinkClosed
from quadcosim.core import waiting

log = logging.getLogger(__name__)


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
    spin_wait : float
        Cap of the spin before a wait blocks [s wall] (:class:`quadcosim.core.waiting.Waiter`
        spins only while it pays); 0 for real time, which never spins.
    """

    def __init__(self, clients: Sequence[HilClient], frame_timeout: float = 30.0, end_grace_usec: int | None = None,
                 spin_wait: float = waiting.DEFAULT_SPIN) -> None:
        self.clients = list(clients)
        self.frame_timeout = frame_timeout
        self.spin_wait = spin_wait  # s wall, see quadcosim.core.waiting
        #: real time: a link closed after this time is the end of the run, not a failure
        self.end_grace_usec = end_grace_usec
        self.poller = waiting.make_poller()
        self.waiter = waiting.Waiter(self.poller, spin_wait)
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
            for fd, _ev in self.waiter.poll(min(100.0, (limit - waited) * 1000.0 + 1.0)):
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
