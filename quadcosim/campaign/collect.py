"""A campaign's metrics, read from a finished run's ``metrics.json`` or ``timing.json``.

A metric's path walks the JSON tree (:class:`quadcosim.campaign.schema.Metric`): names and
``[i]`` step into tables and lists, ``*`` takes every entry (the metric's ``reduce`` makes them
one number), and ``{key}`` is replaced first by that key's value in the run's scenario (so
``vehicles.{disturbances[0].vehicle}.control_effort.rotor`` is the disturbed vehicle's effort).
A path that leads nowhere, or to ``null`` (e.g. a disturbance never rejected), gives NaN.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from quadcosim.campaign import keys as keypaths
from quadcosim.campaign.schema import Metric
from quadcosim.results import layout

_STEP = re.compile(r"\.?([^.\[\]]+)|\[(\d+|\*)\]")
_PLACEHOLDER = re.compile(r"\{([^{}]+)\}")


def resolve_path(path: str, scenario: Mapping[str, Any]) -> str:
    """``path`` with every ``{key}`` replaced by that key's value in ``scenario`` (its data)."""
    def value(m: re.Match[str]) -> str:
        try:
            return str(keypaths.get_key(scenario, m.group(1)))
        except keypaths.KeyPathError:
            return "\0missing"

    return _PLACEHOLDER.sub(value, path)


def _steps(path: str) -> list[str | int]:
    return [m.group(1) if m.group(1) is not None else (m.group(2) if m.group(2) == "*" else int(m.group(2)))
            for m in _STEP.finditer(path)]


def lookup(tree: Any, path: str) -> list[float]:
    """The finite numbers ``path`` reaches in ``tree`` (``*`` may reach several; booleans and
    non-numbers are left out)."""
    nodes = [tree]
    for step in _steps(path):
        nxt = []
        for node in nodes:
            if step == "*":
                if isinstance(node, Mapping):
                    nxt.extend(node.values())
                elif isinstance(node, Sequence) and not isinstance(node, str):
                    nxt.extend(node)
            elif isinstance(step, int):
                if isinstance(node, Sequence) and not isinstance(node, str) and -len(node) <= step < len(node):
                    nxt.append(node[step])
            elif isinstance(node, Mapping) and step in node:
                nxt.append(node[step])
        nodes = nxt
    return [float(n) for n in nodes if isinstance(n, (int, float)) and not isinstance(n, bool) and math.isfinite(n)]


def reduce_values(values: list[float], how: str | None) -> float:
    """One number from the values a path reached (NaN when none)."""
    if not values:
        return math.nan
    if how is None:
        return values[0]
    if how == "sum":
        return float(sum(values))
    if how == "mean":
        return float(sum(values) / len(values))
    if how == "max":
        return max(values)
    if how == "min":
        return min(values)
    raise ValueError(f"reduce {how!r}: allowed sum, mean, max, min")


def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def collect(folder: str | Path, metrics: Sequence[Metric], scenario: Mapping[str, Any]) -> dict[str, float]:
    """Metric name → value for the run in ``folder`` (NaN where a path leads nowhere);
    ``scenario`` is the run's scenario data (for ``{key}`` in paths)."""
    folder = Path(folder)
    files = {"metrics": _read(folder / layout.METRICS_FILE), "timing": _read(folder / layout.TIMING_FILE)}
    return {m.name: reduce_values(lookup(files[m.source], resolve_path(m.path, scenario)), m.reduce) for m in metrics}
