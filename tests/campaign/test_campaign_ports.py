"""Port slots: disjoint port sets for any team size, one holder per slot across processes and
threads, a slot whose ports something else holds passed over, and no reservation outliving a
killed holder."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import pytest
from quadcosim.core import ports
from quadcosim.core.schema.scenario import MAX_VEHICLES

from quadcosim.campaign import portslots


@pytest.fixture(autouse=True)
def own_lock_dir(tmp_path, monkeypatch):
    """Slots of these tests' own (other runs on this host keep theirs)."""
    monkeypatch.setenv(portslots.LOCK_DIR_ENV, str(tmp_path / "locks"))


def test_slots_never_share_a_port_whatever_the_team_sizes():
    slots = portslots.SLOTS
    # 24 slots, each holding a 254-vehicle run's ports (their 490 offboard ports no longer
    # overlap, see core/ports.py), far more concurrent runs than a host's cores fly
    assert len(slots) >= 20
    sets = [{p for _, p in ports.run_ports(MAX_VEHICLES, off)} for off in slots]
    seen: set[int] = set()
    for s in sets:
        assert not s & seen
        seen |= s
    assert max(seen) <= 65535
    # a smaller team's ports are a subset of its slot's
    assert {p for _, p in ports.run_ports(3, slots[5])} <= sets[5]
    # the first slots stay below Linux's ephemeral port range (11 of them for 254-vehicle teams)
    assert max(max(s) for s in sets[:10]) < 32768


def test_two_holders_get_two_slots_and_a_released_slot_is_reused():
    with portslots.reserve(3) as a, portslots.reserve(30) as b:
        assert a != b and {a, b} <= set(portslots.SLOTS)
    with portslots.reserve(3) as c:
        assert c == min(a, b)  # the lowest free slot (unless something else took its ports meanwhile)


def test_a_slot_whose_ports_are_taken_is_passed_over():
    first = portslots.SLOTS[0]
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as a gateway listens
        s.bind(("127.0.0.1", ports.hil_port(0, first)))
        s.listen()
        with portslots.reserve(3) as offset:
            assert offset in portslots.SLOTS[1:]


HOLD = """
import sys, time
from quadcosim.campaign import portslots
with portslots.reserve(3) as offset:
    print(offset, flush=True)
    time.sleep(600)
"""


def test_a_killed_holder_leaves_no_reservation(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", HOLD], stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        with portslots.reserve(3) as offset:
            assert offset != held
    finally:
        holder.kill()
        holder.wait()
    t0 = time.monotonic()
    with portslots.reserve(3, wait=5.0) as offset:
        assert offset == held
    assert time.monotonic() - t0 < 5.0
