"""Waiting for a peer's bytes in lockstep: spin briefly on a non-blocking poll, then block.

Why: in lockstep each side sleeps while the other computes. On an idle machine a process
blocked in ``poll`` is woken through a sleeping core, which costs tens of µs per direction —
more than a plant step. Polling without blocking for a short while first keeps the core awake
for the answer that is about to come; after ``spin`` seconds the wait blocks as usual, so a
slow peer costs no more CPU than that. The bytes and their order are unchanged: spinning only
changes when they are read.
"""

from __future__ import annotations

import select
import time

#: default spin before blocking [s]: covers one team step of the other side in the paper's runs
DEFAULT_SPIN = 0.0005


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
    """``poller.poll(timeout_ms)``, but first up to ``spin`` seconds of non-blocking polls."""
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
