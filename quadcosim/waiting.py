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


def poll(poller: select.poll, timeout_ms: float, spin: float = DEFAULT_SPIN) -> list[tuple[int, int]]:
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
