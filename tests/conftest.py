"""Shared fixtures: a free port offset per test so parallel runs never collide."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadcosim.core.ports import free_offset


@pytest.fixture
def port_offset() -> int:
    """A port offset under which a run of up to 8 vehicles finds all its ports free."""
    return free_offset(8)


@pytest.fixture(scope="session")
def scenarios_dir() -> Path:
    """The shipped scenarios folder."""
    return Path(__file__).resolve().parents[1] / "scenarios"
