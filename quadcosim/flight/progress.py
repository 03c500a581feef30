"""A one-line progress bar on stderr: simulated time, speed as a multiple of real time, ETA.

While the run flies, the speed is the present one: simulated over wall time across the last
:data:`WINDOW` wall seconds, so a speed change (``+``/``-`` in real time) or a pause shows at
once. The final line shows the flight's speed as ``timing.json`` and the command's last line
give it (passed to :meth:`ProgressBar.finish`); without it, the mean since the first update
that showed simulated time passing, so the processes' start-up does not count.

No dependency: on a terminal the line is redrawn in place (``\\r``); on anything else a plain
line is written at most every ``plain_every`` wall seconds, so logs stay short.
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import TextIO

#: wall seconds over which the running speed is measured
WINDOW = 2.0


class ProgressBar:
    """Progress of a run of ``total`` simulated seconds.

    Parameters
    ----------
    total : float
        Simulated duration [s].
    stream : text stream
        Default ``sys.stderr``.
    width : int
        Characters of the bar.
    label : str
        Shown before the bar.
    plain_every : float
        Wall seconds between lines when ``stream`` is not a terminal.
    """

    def __init__(self, total: float, stream: TextIO | None = None, width: int = 30, label: str = "", plain_every: float = 10.0) -> None:
        self.total = max(float(total), 1e-9)
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.label = label
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.plain_every = plain_every
        self.t0 = time.monotonic()
        self._last_plain = -1e9
        self._shown = False
        self.note = ""
        #: (simulated [s], wall [s] since t0) of the first update with simulated time passing
        self._origin: tuple[float, float] | None = None
        #: (wall [s] since t0, simulated [s]) of the updates of the last WINDOW seconds
        self._recent: deque[tuple[float, float]] = deque()

    def line(self, t_sim: float, wall: float, speed: float | None = None) -> str:
        """The text of the bar at simulated time ``t_sim`` [s] after ``wall`` seconds (speed
        ``t_sim / wall`` unless given)."""
        frac = min(max(t_sim / self.total, 0.0), 1.0)
        n = int(round(frac * self.width))
        if speed is None:
            speed = t_sim / wall if wall > 0 else 0.0
        eta = (self.total - t_sim) / speed if speed > 0 else float("nan")
        eta_txt = f"{eta:5.0f} s" if eta == eta else "    ? s"
        bar = "#" * n + "." * (self.width - n)
        head = f"{self.label} " if self.label else ""
        tail = f"  {self.note}" if self.note else ""
        return f"{head}[{bar}] {t_sim:7.2f}/{self.total:.2f} s sim  x{speed:6.1f} real time  ETA {eta_txt}{tail}"

    def _mean_speed(self, t_sim: float, wall: float) -> float:
        """Simulated over wall time since the first update that showed simulated time passing."""
        if self._origin is None:
            if t_sim <= 0.0:
                return 0.0
            self._origin = (t_sim, wall)
        t0, w0 = self._origin
        return (t_sim - t0) / (wall - w0) if wall > w0 and t_sim > t0 else 0.0

    def speed(self, t_sim: float, wall: float) -> float:
        """Record simulated time ``t_sim`` [s] at ``wall`` seconds since the bar began and return the
        present speed (× real time): over the last :data:`WINDOW` seconds once that much has passed."""
        mean = self._mean_speed(t_sim, wall)
        if self._origin is None:
            return mean
        recent = self._recent
        recent.append((wall, t_sim))
        while len(recent) > 2 and wall - recent[1][0] >= WINDOW:
            recent.popleft()
        w0, s0 = recent[0]
        if wall - w0 < 0.5 * WINDOW:
            return mean
        return max(t_sim - s0, 0.0) / (wall - w0)

    def update(self, t_sim: float) -> None:
        """Redraw for simulated time ``t_sim`` [s]."""
        wall = time.monotonic() - self.t0
        speed = self.speed(t_sim, wall)
        if self.tty:
            self.stream.write("\r" + self.line(t_sim, wall, speed) + "\x1b[K")
            self.stream.flush()
            self._shown = True
        elif wall - self._last_plain >= self.plain_every:
            self._last_plain = wall
            self.stream.write(self.line(t_sim, wall, speed) + "\n")
            self.stream.flush()

    def finish(self, t_sim: float, speed: float | None = None) -> None:
        """Draw the final state with the flight's ``speed`` (× real time; default the mean
        since simulated time began to pass) and end the line."""
        wall = time.monotonic() - self.t0
        line = self.line(t_sim, wall, speed if speed is not None else self._mean_speed(t_sim, wall))
        self.stream.write(("\r" if self.tty else "") + line + ("\x1b[K" if self.tty else "") + "\n")
        self.stream.flush()
