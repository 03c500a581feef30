"""Waiting for a peer's bytes in lockstep: spin on a non-blocking poll while it pays, then block.

Why spin at all: in lockstep each side sleeps while the other computes. On an idle machine a
process blocked in ``poll`` is woken through a sleeping core, which costs tens of µs per
direction — more than a plant step. Polling without blocking for a short while first keeps the
core awake for the answer that is about to come.

Why not always: a spinning process that loses its core (another process wants it: a plotting
window, a ground station, a second run) holds up the peer it waits for, and a spin longer than
the answers take burns a core for nothing. So a :class:`Waiter` spins only while it pays:

* **as long as answers take**: it keeps the durations of its last waits and spins at most a
  little longer than most of them took (:data:`SPIN_QUANTILE`, :data:`SPIN_MARGIN`), never
  longer than its cap; when most answers take longer than the cap, it does not spin;
* **only while it keeps its core**: each spinning wait reads the thread's involuntary context
  switches (``getrusage``) and its CPU time against the wall clock; a wait in which the
  thread was preempted, or lost more than :data:`STOLEN_FRACTION` of the spin, counts as a
  loss. After :data:`LOSSES_TO_BACK_OFF` losses within the last :data:`LOSS_WINDOW` spinning
  waits it stops spinning for a back-off (:data:`BACK_OFF` s of wall time, doubling while the
  losses go on, up to :data:`BACK_OFF_MAX`), then tries again;
* **never in real time** (``Waiter(..., spin=0)``): a paced loop waits for its deadline, and a
  spin there is pure cost.

The bytes and their order are unchanged: the waiting only changes when they are read.
"""

from __future__ import annotations

import select
import time

try:  # Linux: the thread's own counters (a process may have helper threads)
    import resource

    _RUSAGE_WHO = getattr(resource, "RUSAGE_THREAD", resource.RUSAGE_SELF)
    _getrusage = resource.getrusage
except ImportError:  # pragma: no cover (not POSIX)
    resource = None
    _getrusage = None

#: default cap of a spin before blocking [s]: covers one team step of the other side in the paper's runs
DEFAULT_SPIN = 0.0005
#: the spin covers this quantile of the recent waits' durations …
SPIN_QUANTILE = 0.8
#: … times this factor (answers a little slower than usual are still caught)
SPIN_MARGIN = 1.5
#: waits remembered for the quantile
HISTORY = 32
#: a spinning wait whose thread got less than this share of the wall time is a loss (stolen time)
STOLEN_FRACTION = 0.25
#: losses within the last LOSS_WINDOW spinning waits that stop the spinning
LOSSES_TO_BACK_OFF = 2
LOSS_WINDOW = 16
#: first and longest back-off without spinning [s wall]
BACK_OFF = 0.25
BACK_OFF_MAX = 8.0


class EpollPoller:
    """``select.poll``'s interface (register, modify, unregister, ``poll(timeout_ms)``) over
    ``select.epoll``, whose cost grows with the descriptors that are ready, not with those
    registered: a team of a hundred vehicles waits on a hundred sockets every few µs.

    Event masks are poll's (``select.POLLIN`` …; on Linux the same numbers as epoll's). A
    descriptor epoll refuses (a regular file, ``/dev/null``) is always ready, as poll reports it.
    """

    def __init__(self) -> None:
        self._ep = select.epoll()
        self._fds: set[int] = set()
        self._always: dict[int, int] = {}

    def register(self, fd: int, mask: int = select.POLLIN | select.POLLPRI | select.POLLOUT) -> None:
        try:
            self._ep.register(fd, mask)
        except FileExistsError:
            self._ep.modify(fd, mask)
        except PermissionError:
            self._always[fd] = mask & (select.POLLIN | select.POLLOUT)
        self._fds.add(fd)

    def modify(self, fd: int, mask: int) -> None:
        if fd in self._always:
            self._always[fd] = mask & (select.POLLIN | select.POLLOUT)
        else:
            self._ep.modify(fd, mask)

    def unregister(self, fd: int) -> None:
        """Forget ``fd`` (KeyError if it was not registered, as poll); a descriptor closed in
        the meantime has already left epoll, which is not an error."""
        if fd not in self._fds:
            raise KeyError(fd)
        self._fds.discard(fd)
        if self._always.pop(fd, None) is None:
            try:
                self._ep.unregister(fd)
            except OSError:
                pass

    def poll(self, timeout_ms: float | None = None) -> list[tuple[int, int]]:
        if self._always:
            return [*self._always.items(), *self._ep.poll(0)]
        if timeout_ms is None or timeout_ms < 0:
            return self._ep.poll(-1)
        return self._ep.poll(timeout_ms / 1000.0)

    def close(self) -> None:
        self._ep.close()


def make_poller() -> EpollPoller | select.poll:
    """The poller of a lockstep loop: :class:`EpollPoller` where epoll exists, else ``select.poll()``."""
    return EpollPoller() if hasattr(select, "epoll") else select.poll()


def close_poller(poller: EpollPoller | select.poll) -> None:
    """Release a poller's descriptor (epoll holds one; ``select.poll`` none)."""
    close = getattr(poller, "close", None)
    if close is not None:
        close()


def poll(poller: EpollPoller | select.poll, timeout_ms: float, spin: float = DEFAULT_SPIN) -> list[tuple[int, int]]:
    """``poller.poll(timeout_ms)``, but first up to ``spin`` seconds of non-blocking polls (a
    fixed spin, for one-off waits; loops use a :class:`Waiter`)."""
    events = poller.poll(0)
    if events or timeout_ms <= 0.0:
        return events
    if spin > 0.0:
        end = time.perf_counter() + spin
        while time.perf_counter() < end:
            events = poller.poll(0)
            if events:
                return events
    return poller.poll(timeout_ms)


class Waiter:
    """The waits of one loop on one poller: spin while it pays, then block (module docstring).

    Parameters
    ----------
    poller : EpollPoller or select.poll
        What is waited on (the loop registers and unregisters its descriptors there).
    spin : float
        Cap of a spin [s wall] (``spin_wait`` of the configs); 0 never spins (real time).

    Attributes
    ----------
    counters : dict
        ``waits`` (waits that had to wait), ``spun`` (of those, the ones that spun), ``caught``
        (the events came during the spin), ``blocked`` (ended in a blocking poll), ``losses``
        (spinning waits that lost the core), ``back_offs`` (times spinning was stopped for it).
    """

    __slots__ = ("poller", "cap", "_poll", "_history", "_k", "_spin", "_losses", "_loss_k", "_off_until", "_back_off",
                 "_clean", "counters")  # fmt: skip

    def __init__(self, poller: EpollPoller | select.poll, spin: float = DEFAULT_SPIN) -> None:
        self.poller = poller
        self.cap = max(0.0, float(spin))
        self._poll = poller.poll
        self._history = [0.0] * HISTORY  # the last waits' durations [s]
        self._k = 0
        self._spin = self.cap  # until the first HISTORY waits are in
        self._losses = [False] * LOSS_WINDOW
        self._loss_k = 0
        self._off_until = 0.0  # monotonic [s]: no spin before (0: not backing off)
        self._back_off = BACK_OFF
        self._clean = 0  # spinning waits in a row that kept the core
        self.counters = dict(waits=0, spun=0, caught=0, blocked=0, losses=0, back_offs=0)

    @property
    def spin(self) -> float:
        """The spin the next wait may take [s] (0 while backing off or when spinning does not pay)."""
        return 0.0 if time.monotonic() < self._off_until else self._spin

    def poll(self, timeout_ms: float) -> list[tuple[int, int]]:
        """``poller.poll(timeout_ms)`` after a spin of at most :attr:`spin` (``timeout_ms`` <= 0:
        one look, no wait)."""
        events = self._poll(0)
        if events or timeout_ms <= 0.0:
            if events:
                self._record(0.0)
            return events
        c = self.counters
        c["waits"] += 1
        spin = self._spin
        clock = time.perf_counter
        start = clock()
        if spin > 0.0 and (self._off_until == 0.0 or time.monotonic() >= self._off_until):
            c["spun"] += 1
            switches = _getrusage(_RUSAGE_WHO).ru_nivcsw if _getrusage is not None else 0
            cpu0 = time.thread_time()
            end = start + spin
            poll = self._poll
            now = start
            while now < end:
                events = poll(0)
                now = clock()
                if events:
                    break
            self._check_core(now - start, time.thread_time() - cpu0, switches)
            if events:
                c["caught"] += 1
                self._record(now - start)
                return events
        events = self._poll(timeout_ms)
        c["blocked"] += 1
        self._record(clock() - start)
        return events

    def _record(self, waited: float) -> None:
        """Remember a wait's duration [s]; every HISTORY waits, set the spin from them."""
        k = self._k
        self._history[k] = waited
        k += 1
        if k == HISTORY:
            k = 0
            typical = sorted(self._history)[int(SPIN_QUANTILE * (HISTORY - 1))]
            # Most answers take longer than the cap: a spin would mostly burn the cap for nothing.
            # The waits are still recorded while blocking, so the spin comes back when they shorten.
            self._spin = 0.0 if typical > self.cap else min(self.cap, SPIN_MARGIN * typical + 20e-6)
        self._k = k

    def _check_core(self, wall: float, cpu: float, switches0: int) -> None:
        """Count a spin in which the thread was preempted or got too little of the wall time
        [s]; stop spinning for a back-off after LOSSES_TO_BACK_OFF in the last LOSS_WINDOW."""
        lost = _getrusage is not None and _getrusage(_RUSAGE_WHO).ru_nivcsw != switches0
        if not lost and wall > 50e-6:
            lost = cpu < (1.0 - STOLEN_FRACTION) * wall
        i = self._loss_k
        self._losses[i] = lost
        self._loss_k = (i + 1) % LOSS_WINDOW
        if not lost:
            self._clean += 1
            if self._clean >= 4 * LOSS_WINDOW:
                self._back_off = BACK_OFF  # a long clean stretch: the next back-off starts short again
            return
        self._clean = 0
        self.counters["losses"] += 1
        if sum(self._losses) >= LOSSES_TO_BACK_OFF:
            self.counters["back_offs"] += 1
            self._off_until = time.monotonic() + self._back_off
            self._back_off = min(BACK_OFF_MAX, 2.0 * self._back_off)
            self._losses = [False] * LOSS_WINDOW
