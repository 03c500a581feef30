"""Helpers of the end-to-end tests: fly a scenario (or a shortened copy) into a temporary folder."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from quadcosim.core.ports import free_offset
from quadcosim.flight.runner import RunResult, run_scenario
from quadcosim.core.schema.scenario import load_scenario, replace_in

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"


def fly(name: str, out: Path, duration: float | None = None, **kwargs) -> tuple[RunResult, dict]:
    """Fly ``scenarios/<name>.toml`` (optionally shortened) in lockstep; return the result and its metrics."""
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    if duration is not None:
        sc = replace_in(sc, duration=duration)
    kwargs.setdefault("port_offset", free_offset(len(sc.vehicles) + 2))
    result = run_scenario(sc, out, progress=False, **kwargs)
    metrics = json.loads((result.folder / "metrics.json").read_text(encoding="utf-8"))
    return result, metrics


@pytest.fixture(scope="module")
def module_tmp(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("runs")


@pytest.fixture(scope="session")
def flight():
    """The :func:`fly` helper."""
    return fly
