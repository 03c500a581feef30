"""A run's child processes end with the process that started them, whatever ends it.

The runner starts the gateways, the team's controller and the obstacle pilots in sessions of
their own (so that a terminal's Ctrl-C reaches only the runner, which stops them in order). If
the runner itself dies (SIGKILL, a crash, a second signal), nothing would stop them: they
would fly on with parent 1, holding every port of the run. So the runner names itself in the
environment (:data:`PARENT_ENV`) and each child calls :func:`follow_parent` first thing: on
Linux the kernel sends it SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``),
elsewhere a daemon thread watches the parent's pid. SIGTERM is how the runner stops them too,
so a child ends the same way, writing what it holds.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

#: environment variable holding the pid of the process a child must not outlive
PARENT_ENV = "QUADCOSIM_PARENT_PID"
_PR_SET_PDEATHSIG = 1
_WATCH_PERIOD = 0.5  # s wall, the fallback's poll of the parent's pid


def child_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default: this process's) naming this process as the parent to follow."""
    out = dict(os.environ if env is None else env)
    out[PARENT_ENV] = str(os.getpid())
    return out


def follow_parent() -> bool:
    """End this process with SIGTERM when the parent named in :data:`PARENT_ENV` dies.

    Returns False (and does nothing) when the variable is not set, e.g. a gateway started by
    hand. If the parent is already gone, SIGTERM is sent at once.
    """
    raw = os.environ.get(PARENT_ENV, "")
    if not raw.isdigit():
        return False
    parent = int(raw)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if not armed:
        threading.Thread(target=_watch, args=(parent,), name="parent-watch", daemon=True).start()
    if os.getppid() != parent:  # the parent died before the kernel was told to watch it
        os.kill(os.getpid(), signal.SIGTERM)
    return True


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_WATCH_PERIOD)
    os.kill(os.getpid(), signal.SIGTERM)
