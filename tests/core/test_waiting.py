"""The lockstep waits: the epoll poller keeps poll's behaviour, and the spin changes no bytes."""

from __future__ import annotations

import os
import select
import socket

import pytest

from quadcosim.core import waiting

needs_epoll = pytest.mark.skipif(not hasattr(select, "epoll"), reason="epoll is Linux only")


@needs_epoll
def test_epoll_poller_reports_what_poll_reports():
    ep, pl = waiting.EpollPoller(), select.poll()
    pairs = [socket.socketpair() for _ in range(5)]
    try:
        for a, _b in pairs:
            ep.register(a.fileno(), select.POLLIN)
            pl.register(a.fileno(), select.POLLIN)
        assert ep.poll(0) == pl.poll(0) == []
        pairs[1][1].send(b"x")
        pairs[3][1].send(b"y")
        assert sorted(ep.poll(10)) == sorted(pl.poll(10)) == sorted([(pairs[1][0].fileno(), select.POLLIN),
                                                                      (pairs[3][0].fileno(), select.POLLIN)])
        pairs[4][1].close()  # the peer hangs up: readable (end of file), as poll says
        assert {fd for fd, _ in ep.poll(0)} == {fd for fd, _ in pl.poll(0)}
        # a descriptor closed while registered is forgotten without error; an unknown one is a KeyError
        fd = pairs[0][0].fileno()
        pairs[0][0].close()
        ep.unregister(fd)
        with pytest.raises(KeyError):
            ep.unregister(fd)
    finally:
        for a, b in pairs:
            a.close()
            b.close()
        ep.close()


@needs_epoll
def test_descriptors_epoll_refuses_are_always_ready_as_with_poll():
    ep = waiting.EpollPoller()
    fd = os.open(os.devnull, os.O_RDONLY)
    try:
        ep.register(fd, select.POLLIN)
        assert ep.poll(0) == [(fd, select.POLLIN)]
        ep.unregister(fd)
        assert ep.poll(0) == []
    finally:
        os.close(fd)
        ep.close()


def test_spin_returns_the_bytes_that_arrive_during_it():
    a, b = socket.socketpair()
    p = waiting.make_poller()
    try:
        p.register(a.fileno(), select.POLLIN)
        assert waiting.poll(p, 0.0, spin=0.01) == []  # no wait asked: one look
        b.send(b"z")
        assert [fd for fd, _ in waiting.poll(p, 1000.0, spin=0.01)] == [a.fileno()]
        assert a.recv(8) == b"z"
    finally:
        a.close()
        b.close()
