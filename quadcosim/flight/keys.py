"""Keys from the terminal during a real-time run: space pauses and resumes, ``+`` doubles and
``-`` halves the speed; each key becomes a control line for the gateways (:mod:`quadcosim.gateway.control`)."""

from __future__ import annotations

import os
import sys

class TerminalKeys:
    """Keys from a terminal stdin, without echo or line buffering (real-time control)."""

    def __init__(self) -> None:
        self.active = False
        if not sys.stdin.isatty():
            return
        import termios
        import tty

        self.fd = sys.stdin.fileno()
        self.saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self.active = True

    def read(self) -> str:
        if not self.active:
            return ""
        import select

        out = ""
        while select.select([self.fd], [], [], 0)[0]:
            ch = os.read(self.fd, 1)
            if not ch:
                break
            out += ch.decode(errors="ignore")
        return out

    def close(self) -> None:
        if self.active:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)
            self.active = False


#: slowest real-time speed the keys go down to [sim s per wall s]
MIN_SPEED = 1.0 / 1024.0


def key_command(ch: str, speed: float, paused: bool, max_speed: float) -> tuple[str | None, float, bool]:
    """The gateways' control line for key ``ch`` (None for another key), and the speed and pause
    state it leaves."""
    if ch == " ":
        paused = not paused
        return ("pause" if paused else "resume"), speed, paused
    if ch == "+":
        speed = min(speed * 2.0, max_speed)
        return f"speed {speed:g}", speed, paused
    if ch == "-":
        speed = max(speed / 2.0, MIN_SPEED)
        return f"speed {speed:g}", speed, paused
    return None, speed, paused
