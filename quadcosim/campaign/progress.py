"""The campaign's progress line on stderr: runs done, failed, running and remaining, and an ETA.

On a terminal the line is redrawn in place; elsewhere (a log file, CI) a line is written for
every run that finishes, so the log says which run ended how. The ETA is the remaining runs
over the rate at which runs finished since this process began (a resumed campaign counts only
its own), shown once a run has finished.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def duration_text(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``2 h 07 min``."""
    if seconds != seconds or seconds == float("inf"):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class CampaignProgress:
    """Progress of ``total`` runs, ``already`` of which had finished before this process began."""

    def __init__(self, total: int, already: int = 0, label: str = "", stream: TextIO | None = None,
                 width: int = 24) -> None:  # fmt: skip
        self.total = total
        self.already = already
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.done = self.failed = self.running = 0
        self._shown = False

    def eta(self) -> float:
        """Seconds until every run is finished, at this session's rate (nan before a run finished)."""
        finished_here = self.done + self.failed - self.already
        elapsed = time.monotonic() - self.t0
        if finished_here <= 0 or elapsed <= 0:
            return float("nan")
        return (self.total - self.done - self.failed) * elapsed / finished_here

    def line(self) -> str:
        finished = self.done + self.failed
        n = int(round(self.width * finished / self.total)) if self.total else self.width
        remaining = self.total - finished - self.running
        head = f"{self.label} " if self.label else ""
        return (f"{head}[{'#' * n}{'.' * (self.width - n)}] {finished}/{self.total}: {self.done} done, "
                f"{self.failed} failed, {self.running} running, {max(remaining, 0)} remaining, "
                f"ETA {duration_text(self.eta())}")

    def update(self, done: int, failed: int, running: int, event: str | None = None) -> None:
        """Redraw with these counts; ``event`` (e.g. ``run 3 done in 4.1 s``) is the line's news."""
        changed = (done, failed, running) != (self.done, self.failed, self.running)
        self.done, self.failed, self.running = done, failed, running
        if self.tty:
            if changed or not self._shown:
                self.stream.write("\r" + self.line() + "\x1b[K")
                self.stream.flush()
                self._shown = True
        elif event is not None:
            self.stream.write(f"{event} | {self.line()}\n")
            self.stream.flush()

    def message(self, text: str) -> None:
        """A line of its own (the bar is redrawn after it on a terminal)."""
        if self.tty and self._shown:
            self.stream.write("\r\x1b[K")
        self.stream.write(text + "\n")
        if self.tty and self._shown:
            self.stream.write(self.line())
        self.stream.flush()

    def finish(self) -> None:
        """End the bar's line."""
        if self.tty and self._shown:
            self.stream.write("\r" + self.line() + "\x1b[K\n")
            self.stream.flush()
