"""Shared fixtures: a free port offset per test so parallel runs never collide."""

from __future__ import annotations

import pytest

from quadcosim.ports import free_offset


@pytest.fixture
def port_offset() -> int:
    """A port offset under which a run of up to 8 vehicles finds all its ports free."""
    return free_offset(8)
