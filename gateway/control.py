"""Real-time control of a running gateway: pause, resume and speed, as lines of text.

The channel is a file descriptor the gateway polls with its sockets (``quadcosim gateway
--control stdin`` reads its standard input; the scenario runner writes to that pipe). One
command per line, ASCII, words separated by blanks:

``pause``
    Stop the simulation clock: no plant steps and no sensor frames until ``resume``.
``resume``
    Start the clock again from where it stopped (no catching up on the paused time); every
    vehicle's command-hold timer starts afresh, so a pause never cuts the motors.
``speed X``
    Simulated seconds per wall second, ``0 < X ≤ 1000`` (1 = real time). Takes effect at the
    next step; a paused gateway stays paused at the new speed.
``status``
    Only report the state.

Each applied command is reported as one JSON object, ``{"event": "control", "command": …,
"paused": …, "speed": …, "t": …}`` (``t`` = simulation time [s] of the first vehicle when it
took effect), to the ``on_control`` callback of :func:`quadcosim.gateway.server.serve`; the
``quadcosim gateway`` command prints it on stdout as ``QUADCOSIM_GATEWAY_CONTROL {json}``. A bad
line is refused with a warning naming the command and what is allowed, and the gateway goes on.
The commands act in real-time mode; in lockstep (where the autopilot sets the pace) they are
refused with a warning. End of file on the channel just closes it.
"""

from __future__ import annotations

import logging
import math

log = logging.getLogger(__name__)

MAX_SPEED = 1000.0
_MAX_LINE = 256


class ControlError(ValueError):
    """A control line that cannot be applied (the message says why and what is allowed)."""


class RealTimeControl:
    """The state the control lines set: ``paused`` and ``speed`` (sim s per wall s).

    ``version`` grows with every applied command, so the loop sees a change cheaply.
    """

    def __init__(self, speed: float) -> None:
        self.paused = False
        self.speed = float(speed)
        self.version = 0

    def apply(self, line: str) -> str:
        """Apply one command line; return the command's name or raise :class:`ControlError`."""
        words = line.split()
        if not words:
            raise ControlError("empty control line; commands: pause, resume, speed X, status")
        cmd = words[0].lower()
        if cmd in ("pause", "resume", "status") and len(words) == 1:
            if cmd != "status":
                self.paused = cmd == "pause"
                self.version += 1
            return cmd
        if cmd == "speed" and len(words) == 2:
            try:
                value = float(words[1])
            except ValueError:
                value = math.nan
            if not (math.isfinite(value) and 0.0 < value <= MAX_SPEED):
                raise ControlError(f"'speed {words[1]}' refused: give a number 0 < X <= {MAX_SPEED:g} (sim s per wall s)")
            self.speed = value
            self.version += 1
            return cmd
        raise ControlError(f"unknown control command {line.strip()[:60]!r}; commands: pause, resume, speed X, status")


class LineBuffer:
    """Splits bytes read from the channel into lines (an over-long line is dropped, with a warning)."""

    def __init__(self) -> None:
        self._buf = b""

    def feed(self, data: bytes) -> list[str]:
        """Complete lines in ``data`` (decoded, without the newline)."""
        lines = (self._buf + data).split(b"\n")
        self._buf = lines.pop()
        if len(self._buf) > _MAX_LINE:
            log.warning("control: a line longer than %d bytes was dropped", _MAX_LINE)
            self._buf = b""
        return [raw.decode("ascii", errors="replace") for raw in lines if raw.strip()]
