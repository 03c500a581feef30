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


def _waiter_with_peer(spin: float, delay: float, n: int):
    """A Waiter waiting ``n`` times for a byte a peer thread sends ``delay`` s after each ask."""
    import threading
    import time

    a, b = socket.socketpair()
    p = waiting.make_poller()
    p.register(a.fileno(), select.POLLIN)
    w = waiting.Waiter(p, spin)
    asked = threading.Event()
    stop = threading.Event()

    def peer():
        while not stop.is_set():
            if asked.wait(0.5):
                asked.clear()
                time.sleep(delay)
                b.send(b"x")

    t = threading.Thread(target=peer, daemon=True)
    t.start()
    got = []
    try:
        for _ in range(n):
            asked.set()
            events = w.poll(2000.0)
            got.append([fd for fd, _ in events])
            a.recv(8)
    finally:
        stop.set()
        t.join(2.0)
        a.close()
        b.close()
        waiting.close_poller(p)
    return w, got


def test_a_waiter_returns_what_the_poller_reports_whether_it_spins_or_blocks():
    for spin in (0.0, 0.002):
        w, got = _waiter_with_peer(spin, 0.0005, 40)
        assert all(len(g) == 1 for g in got)
        assert w.counters["waits"] == w.counters["blocked"] + w.counters["caught"]


def test_a_real_time_waiter_never_spins():
    w, _ = _waiter_with_peer(0.0, 0.0, 40)
    assert w.counters["spun"] == 0 and w.spin == 0.0


def test_the_spin_follows_how_long_answers_take():
    """Answers that always come at once: the spin shrinks to a little more than that; answers
    that take longer than the cap: no spin at all (the recorded waits decide, not the clock)."""
    p = waiting.make_poller()
    w = waiting.Waiter(p, 0.0005)
    for _ in range(waiting.HISTORY):
        w._record(10e-6)
    assert 0.0 < w.spin < 0.0005
    assert w.spin == pytest.approx(waiting.SPIN_MARGIN * 10e-6 + 20e-6)
    for _ in range(waiting.HISTORY):
        w._record(0.003)
    assert w.spin == 0.0
    for _ in range(waiting.HISTORY):
        w._record(0.0)
    assert w.spin > 0.0  # recorded while blocking, the waits bring the spin back
    waiting.close_poller(p)


def test_a_waiter_that_keeps_losing_its_core_stops_spinning_for_a_while():
    p = waiting.make_poller()
    w = waiting.Waiter(p, 0.0005)
    import resource

    for _ in range(waiting.LOSSES_TO_BACK_OFF - 1):
        switches = resource.getrusage(waiting._RUSAGE_WHO).ru_nivcsw  # none during this "spin" …
        w._check_core(200e-6, 40e-6, switches)  # … but most of it went to someone else: stolen time
    assert w.counters["losses"] == waiting.LOSSES_TO_BACK_OFF - 1
    assert w.spin > 0.0
    w._check_core(200e-6, 190e-6, -1)  # an involuntary switch during the spin
    assert w.spin == 0.0 and w.counters["back_offs"] == 1
    w._off_until = 0.0  # the back-off is over
    assert w.spin > 0.0
    assert w._back_off == 2 * waiting.BACK_OFF  # a second one would last longer
    waiting.close_poller(p)
