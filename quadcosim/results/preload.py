"""Imports made while a run flies, on a thread that yields the CPU to the flight.

The results' modules (pyarrow, matplotlib, Pillow …) take about half a second of CPU to import.
The runner and its helper processes import them while the run flies, so that the end of the run
does not pay for them; but a lockstep flight keeps both cores of a small machine busy, and
imports at the same priority slowed it by a third. On Linux the importing thread lowers its own
priority (``setpriority`` on its thread id changes that thread only), so it takes only the CPU
the flight leaves; the thread that later writes the results keeps the process's priority.
"""

from __future__ import annotations

import importlib
import os
import sys
import threading
from collections.abc import Sequence

#: how much nicer than its process the importing thread runs (Linux nice steps)
PRELOAD_NICENESS = 10


def lower_thread_priority(steps: int = PRELOAD_NICENESS) -> bool:
    """Make the calling thread ``steps`` nicer than it is (Linux only; elsewhere, or when the
    system refuses, nothing changes); whether it did."""
    if not sys.platform.startswith("linux"):
        return False
    tid = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + steps))
    except OSError:
        return False
    return True


def import_meanwhile(names: Sequence[str], thread_name: str = "preload") -> threading.Thread:
    """Import the modules ``names`` on a daemon thread of low priority (see the module
    docstring) and return the started thread; join it before using them. A module that fails
    to import stops the thread quietly: the code that needs it imports it again and reports."""

    def load() -> None:
        lower_thread_priority()
        for name in names:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - imported again where used, and reported there
                return

    thread = threading.Thread(target=load, name=thread_name, daemon=True)
    thread.start()
    return thread
