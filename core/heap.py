"""The interpreter's garbage collector around a process's hot loop (gateway, controller)."""

from __future__ import annotations

import gc


def freeze_start_up_heap() -> None:
    """Collect once, then move every object alive now (modules, the FMU's, schemas' and links'
    objects: hundreds of thousands) into the collector's permanent generation, so that the
    collections the loop's own allocations trigger walk only what the loop allocated. Without
    it the gateway of a 100-vehicle lockstep run spent about a tenth of its CPU in the
    collector, and each full collection is a pause of milliseconds in a real-time loop. The
    collector stays on: cycles the loop makes are still freed."""
    gc.collect()
    gc.freeze()
