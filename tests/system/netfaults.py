"""Network faults for the tests, for real on loopback: a TCP relay that delays every chunk by a
random time (jitter, order kept as TCP keeps it) and holds some chunks back as a lost segment
would be until its retransmission, and the check whether the kernel's netem is available for
tests that make their own network namespace."""

from __future__ import annotations

import heapq
import random
import selectors
import shutil
import socket
import subprocess
import threading
import time


class DelayingRelay:
    """Forward TCP ``listen_port`` → ``target_port`` on 127.0.0.1 in both directions, each chunk
    delivered ``delay ± jitter`` seconds after it was read; with probability ``stall`` a chunk
    (and, TCP being ordered, everything after it) waits ``stall_time`` more, as a lost segment
    waits for its retransmission.

    Runs in a daemon thread until :meth:`close`; ``chunks`` counts what it forwarded.
    """

    def __init__(self, listen_port: int, target_port: int, delay: float = 0.005, jitter: float = 0.002,
                 stall: float = 0.0, stall_time: float = 0.2, seed: int = 0) -> None:  # fmt: skip
        self.target_port = target_port
        self.delay, self.jitter, self.stall, self.stall_time = delay, jitter, stall, stall_time
        self.rng = random.Random(seed)
        self.server = socket.socket()
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", listen_port))
        self.server.listen(4)
        self.chunks = 0
        self.stalls = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        self.server.setblocking(False)
        sel.register(self.server, selectors.EVENT_READ)
        peer: dict[socket.socket, socket.socket] = {}
        due: list[tuple[float, int, socket.socket, bytes]] = []  # (when, order, destination, bytes)
        last_due: dict[socket.socket, float] = {}
        order = 0
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                while due and due[0][0] <= now:
                    _, _, dest, data = heapq.heappop(due)
                    try:
                        dest.sendall(data)
                    except OSError:
                        pass
                timeout = min(0.05, max(0.0, due[0][0] - now)) if due else 0.05
                for key, _ in sel.select(timeout):
                    sock = key.fileobj
                    if sock is self.server:
                        client, _ = self.server.accept()
                        upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=5.0)
                        for s in (client, upstream):
                            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                            s.setblocking(False)
                            sel.register(s, selectors.EVENT_READ)
                        peer[client], peer[upstream] = upstream, client
                        continue
                    try:
                        data = sock.recv(65536)
                    except (BlockingIOError, InterruptedError):
                        continue
                    except OSError:
                        data = b""
                    dest = peer.get(sock)
                    if not data or dest is None:
                        for s in (sock, dest):
                            if s is not None:
                                try:
                                    sel.unregister(s)
                                except (KeyError, ValueError):
                                    pass
                                s.close()
                                peer.pop(s, None)
                        continue
                    wait = max(0.0, self.rng.gauss(self.delay, self.jitter))
                    if self.stall and self.rng.random() < self.stall:
                        wait += self.stall_time
                        self.stalls += 1
                    when = max(time.monotonic() + wait, last_due.get(dest, 0.0))  # TCP keeps the order
                    last_due[dest] = when
                    order += 1
                    heapq.heappush(due, (when, order, dest, data))
                    self.chunks += 1
        finally:
            for s in list(peer):
                s.close()
            self.server.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def netem_available() -> str | None:
    """None when this process can make a network namespace with netem on its loopback, else why not."""
    for tool in ("ip", "tc"):
        if shutil.which(tool) is None:
            return f"`{tool}` is not installed"
    name = f"qcs-probe-{random.randrange(1 << 30)}"
    try:
        if subprocess.run(["ip", "netns", "add", name], capture_output=True).returncode != 0:
            return "cannot create a network namespace (needs root)"
        r = subprocess.run(["ip", "netns", "exec", name, "tc", "qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms"],
                           capture_output=True, text=True)  # fmt: skip
        if r.returncode != 0:
            return f"the kernel has no netem qdisc ({r.stderr.strip()})"
        return None
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True)
