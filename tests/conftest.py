"""Shared fixtures: a free port offset per test so parallel runs never collide."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from quadcosim.core.ports import free_offset

# A suite started in the background by a shell without job control (``make test &``, nohup)
# inherits SIGINT ignored, and so would every run the tests start and then stop with SIGINT, as
# a user's Ctrl-C: Python keeps an ignored SIGINT ignored. The tests' processes take Ctrl-C
# whatever started the suite (a handler, unlike SIG_IGN, does not survive exec: children get
# the default, and Python's KeyboardInterrupt).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def port_offset() -> int:
    """A port offset under which a run of up to 8 vehicles finds all its ports free."""
    return free_offset(8)


@pytest.fixture(scope="session")
def scenarios_dir() -> Path:
    """The shipped scenarios folder."""
    return Path(__file__).resolve().parents[1] / "scenarios"
