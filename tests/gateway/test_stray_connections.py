"""Stray TCP connections to a vehicle's HIL port, reproduced on loopback: a vehicle keeps its
answering autopilot (a second connection is refused), and a silent first connection gives way
to the autopilot that waits behind it."""

from __future__ import annotations

import socket
import threading

import pytest

from gateway_support import make_config
from hover_autopilot import HoverAutopilot


def _connect_and_leave_open(port: int, count: int) -> list[socket.socket]:
    """``count`` bare connections that never send a byte (a bounded burst)."""
    return [socket.create_connection(("127.0.0.1", port), timeout=5.0) for _ in range(count)]


def _flies_to_the_end(ap: HoverAutopilot, end: float) -> float:
    last = ap.fly(until_t=end + 1.0)  # the gateway closes the link at its end time
    return last.t


def test_connections_while_the_autopilot_flies_are_refused_and_change_nothing(gateway, port_offset):
    cfg = make_config(port_offset, end_time=1.0)
    port = cfg.vehicles[0].port(cfg.port_offset)
    g = gateway(cfg)
    ap = HoverAutopilot(port=port)
    ap.connect()
    assert ap.fly(until_t=0.2) is not None
    ap._answer(ap.last_state)  # the frame fly() returned unanswered
    strays = _connect_and_leave_open(port, 1) + _connect_and_leave_open(port, 50)
    try:
        assert _flies_to_the_end(ap, 1.0) == pytest.approx(1.0)
    finally:
        for s in strays:
            s.close()
        ap.close()
    counters = g.join()["vehicles"][0]["counters"]
    assert counters["refused_connections"] == 51 and counters["connections"] == 1
    assert counters["disconnects"] == 0 and counters["motor_cuts"] == 0


def test_a_silent_first_connection_gives_way_to_the_autopilot(gateway, port_offset):
    cfg = make_config(port_offset, end_time=0.5)
    port = cfg.vehicles[0].port(cfg.port_offset)
    g = gateway(cfg)
    (stray,) = _connect_and_leave_open(port, 1)  # connects first and never answers
    try:
        ap = HoverAutopilot(port=port)
        ap.connect()  # held until the silent one is dropped (about a second)
        result: list[float] = []
        t = threading.Thread(target=lambda: result.append(_flies_to_the_end(ap, 0.5)))
        t.start()
        t.join(30.0)
        assert result and result[0] == pytest.approx(0.5)
        ap.close()
    finally:
        stray.close()
    counters = g.join()["vehicles"][0]["counters"]
    assert counters["silent_dropped"] == 1 and counters["held_connections"] == 1 and counters["connections"] == 2
