"""Port offsets reserved per host, so concurrent runs of campaigns never share a port.

Why not :func:`quadcosim.core.ports.free_offset` alone: it draws a random offset and checks
that the run's ports are free *now*; two runs starting together on one host can both find the
same (or an overlapping) offset free before either binds, and a run's ports are not one block
but four clusters (HIL 4560 + i, ground 14540..14589, 18570 + i, 24550 + i …), so two offsets
~10,000 apart collide as surely as two equal ones.

Here a run takes a *slot*: slot ``k`` is the port offset ``SLOTS[k]``, and it is held
by an exclusive ``flock`` on the file ``slot-<k>.lock`` in :func:`lock_dir` for as long as the
run's processes live. The kernel drops the lock when its holder dies, even by SIGKILL, so no
reservation outlives its run and nothing has to be cleaned up. The offsets are chosen once
(:func:`slot_offsets`) so that no two slots' port sets overlap for teams of up to
:data:`~quadcosim.core.schema.scenario.MAX_VEHICLES` vehicles: any two runs holding slots on
one host are disjoint, whatever their team sizes. The first 14 slots keep every port below
32768, outside Linux's ephemeral range (where outgoing connections take their local ports).
A slot whose ports something else holds (a ``quadcosim run`` by hand, another program) is
passed over: its ports are still checked free by binding them, as ``free_offset`` does.

All processes of a host that reserve slots must see the same lock folder (``/tmp`` by default,
or ``$QUADCOSIM_PORT_LOCKS``): containers sharing a host's network but not its ``/tmp`` must
share that folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
import time
from collections.abc import Iterator
from functools import cache
from pathlib import Path

from quadcosim.core import ports
from quadcosim.core.schema.scenario import MAX_VEHICLES

#: environment variable naming the lock folder (default: ``<tmp>/quadcosim-port-slots``)
LOCK_DIR_ENV = "QUADCOSIM_PORT_LOCKS"
#: offsets are tried from here, in steps of STEP, up to the last that keeps every port ≤ 65535
FIRST_OFFSET = 1000
STEP = 10
#: how long :func:`reserve` waits for a slot when all are taken [s]
WAIT = 600.0


@cache
def slot_offsets(max_vehicles: int = MAX_VEHICLES) -> tuple[int, ...]:
    """The slots' offsets: greedily, every offset from :data:`FIRST_OFFSET` (step :data:`STEP`)
    whose port set for ``max_vehicles`` vehicles overlaps none taken before.

    A run of fewer vehicles uses a subset of those ports, so runs of any sizes in distinct
    slots never collide.
    """
    base = {p for _, p in ports.run_ports(max_vehicles, 0)}
    top = 65535 - max(base)
    used: set[int] = set()
    out = []
    for off in range(FIRST_OFFSET, top + 1, STEP):
        mine = {p + off for p in base}
        if not mine & used:
            out.append(off)
            used |= mine
    return tuple(out)


def __getattr__(name: str):
    # SLOTS, the slots' offsets, computed on first use (a fifth of a second)
    if name == "SLOTS":
        return slot_offsets()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def lock_dir() -> Path:
    """The folder of the slot lock files (created world-writable: every user's runs share ports)."""
    path = Path(os.environ.get(LOCK_DIR_ENV) or Path(tempfile.gettempdir()) / "quadcosim-port-slots")
    if not path.is_dir():
        path.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(OSError):
            path.chmod(0o1777)
    return path


def _bindable(kind: str, port: int, host: str = "127.0.0.1") -> bool:
    """Whether ``port`` can be bound now. TCP as the gateway binds its HIL port (SO_REUSEADDR):
    a port left in TIME_WAIT by the slot's previous run is free to it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM) as s:
        if kind == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _ports_free(n_vehicles: int, offset: int) -> bool:
    return all(_bindable(kind, port) for kind, port in ports.run_ports(n_vehicles, offset))


def _try_lock(k: int) -> int | None:
    """An open descriptor holding slot ``k``'s lock, or None when another process holds it."""
    fd = os.open(lock_dir() / f"slot-{k}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
    return fd


@contextlib.contextmanager
def reserve(n_vehicles: int, wait: float = WAIT) -> Iterator[int]:
    """Hold the lowest free slot whose ports are free for a run of ``n_vehicles``; yields its offset.

    Each call opens its own lock file descriptor, so threads of one process exclude each other
    too (``flock`` locks belong to the open file, not the process).

    Raises
    ------
    TimeoutError
        No slot came free within ``wait`` seconds.
    """
    if n_vehicles > MAX_VEHICLES:
        raise ValueError(f"{n_vehicles} vehicles: allowed at most {MAX_VEHICLES}")
    deadline = time.monotonic() + wait
    while True:
        for k, offset in enumerate(slot_offsets()):
            fd = _try_lock(k)
            if fd is None:
                continue
            if not _ports_free(n_vehicles, offset):
                os.close(fd)
                continue
            try:
                yield offset
            finally:
                os.close(fd)  # closing the descriptor drops the lock
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"no free port slot on this host after {wait:g} s ({len(slot_offsets())} slots, all "
                               "taken)")
        time.sleep(0.2)
