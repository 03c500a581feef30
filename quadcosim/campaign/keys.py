"""Scenario keys as a campaign addresses them: ``duration``, ``path.length``,
``disturbances[0].force``, ``team[2].position[1]``, and the one key of a campaign's own,
``team.size``.

A key is a path into the scenario's TOML data: names joined by ``.``, array entries by ``[i]``.
:func:`set_key` writes a value at a key of a scenario's data (a plain dict, as ``tomllib`` reads
it), making the tables on the way; an index may be one past the end of an array, which appends
a new entry (a table when the key goes on below it). What the value means is the scenario
schema's to say: the data is validated again afterwards
(:func:`quadcosim.core.schema.scenario.parse_scenario`), so a bad value names its field.

``team.size`` (an integer ≥ 1) resizes the team: the leader and the first followers are kept,
new followers (``follower<k>``, copies of the last follower's vehicle and plant) start at their
default triangle slots behind the leader, and a triangle formation's offsets are re-derived
from its ``spacing`` (:func:`quadcosim.core.schema.scenario.default_triangle_offsets`).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

#: the campaign's own key: the number of team vehicles
TEAM_SIZE = "team.size"
_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_KEY = re.compile(rf"{_NAME}(?:\.{_NAME}|\[\d+\])*")
_PART = re.compile(rf"\.?({_NAME})|\[(\d+)\]")
KEY_ALLOWED = ("a scenario key: names joined by '.', array entries as [i], e.g. duration, path.length, "
               "disturbances[0].force, team[2].position[1]; or team.size")


class KeyPathError(ValueError):
    """A key that does not address the scenario's data; the message says why and what would do."""


def parse_key(key: str) -> tuple[str | int, ...]:
    """``"disturbances[0].force"`` → ``("disturbances", 0, "force")``.

    Raises
    ------
    KeyPathError
        Not of the key syntax (:data:`KEY_ALLOWED`).
    """
    if not isinstance(key, str) or not _KEY.fullmatch(key):
        raise KeyPathError(f"{key!r} is not a key")
    return tuple(m.group(1) if m.group(1) is not None else int(m.group(2)) for m in _PART.finditer(key))


def is_key(key: object) -> bool:
    """Whether ``key`` is of the key syntax."""
    try:
        parse_key(key)  # type: ignore[arg-type]
    except KeyPathError:
        return False
    return True


def format_key(parts: tuple[str | int, ...]) -> str:
    """The inverse of :func:`parse_key`."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A TOML table of overrides as ``key → value``: sub-tables are walked into (``[overrides.path]
    length = 20`` is the key ``path.length``), keys may themselves be paths (``"disturbances[0].time"``);
    every other value (arrays included) is set whole."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and v:
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def set_key(data: dict[str, Any], key: str, value: Any) -> None:
    """Set ``key`` of scenario ``data`` (a dict, changed in place) to a copy of ``value``.

    Raises
    ------
    KeyPathError
        The key is malformed, an index is past the end of its array (one past appends), or a
        step goes into a value that is not a table or an array.
    """
    if key == TEAM_SIZE:
        resize_team(data, value)
        return
    parts = parse_key(key)
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = format_key(parts[:depth]) or "(top level)"
        nxt = None if last else parts[depth + 1]
        if isinstance(part, int):
            if not isinstance(node, list):
                raise KeyPathError(f"{here} is not an array (it is {_kind(node)}), so [{part}] addresses nothing")
            if part > len(node):
                raise KeyPathError(f"{here} has {len(node)} entr{'y' if len(node) == 1 else 'ies'}: index {part} is past its "
                                f"end (allowed: 0 to {len(node)}, {len(node)} appends one)")
            if part == len(node):
                node.append({} if isinstance(nxt, str) else [] if isinstance(nxt, int) else None)
            if last:
                node[part] = copy.deepcopy(value)
            else:
                node = node[part]
        else:
            if not isinstance(node, dict):
                raise KeyPathError(f"{here} is not a table (it is {_kind(node)}), so .{part} addresses nothing")
            if last:
                node[part] = copy.deepcopy(value)
            else:
                if part not in node or node[part] is None:
                    node[part] = [] if isinstance(nxt, int) else {}
                node = node[part]


def get_key(data: Mapping[str, Any], key: str) -> Any:
    """The value at ``key`` of scenario ``data`` (``team.size``: the number of team vehicles).

    Raises
    ------
    KeyPathError
        Nothing is at that key.
    """
    if key == TEAM_SIZE:
        return len(data.get("team", []) or [])
    node: Any = data
    for depth, part in enumerate(parse_key(key)):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            raise KeyPathError(f"{format_key(parse_key(key)[:depth + 1])} is not in the scenario") from None
    return node


def _kind(v: object) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean", int: "an integer",
            float: "a number"}.get(type(v), type(v).__name__)


def resize_team(data: dict[str, Any], size: object) -> None:
    """Resize the team of scenario ``data`` to ``size`` vehicles (see the module docstring)."""
    from quadcosim.core.schema.scenario import default_triangle_offsets

    if not isinstance(size, int) or isinstance(size, bool) or size < 1:
        raise KeyPathError(f"team.size must be an integer >= 1, got {size!r}")
    team = data.get("team")
    if not isinstance(team, list) or not team or not all(isinstance(t, dict) for t in team):
        raise KeyPathError("team.size needs a base scenario with a [[team]] table per vehicle")
    leader = next((t for t in team if t.get("role") == "leader"), team[0])
    followers = [t for t in team if t is not leader]
    form = data.get("formation") if isinstance(data.get("formation"), dict) else {}
    spacing = form.get("spacing", 5.0)
    spacing = float(spacing) if isinstance(spacing, (int, float)) and not isinstance(spacing, bool) and spacing > 0 else 5.0
    slots = default_triangle_offsets(size - 1, spacing)
    names = {t.get("name") for t in team}
    template = followers[-1] if followers else {"role": "follower"}
    origin = leader.get("position", [0.0, 0.0])
    kept = followers[: size - 1]
    for k in range(len(kept), size - 1):
        n = k + 1
        while f"follower{n}" in names:
            n += 1
        name = f"follower{n}"
        names.add(name)
        new = {key: copy.deepcopy(v) for key, v in template.items() if key not in ("name", "position", "initial", "yaw")}
        new.update(name=name, role="follower")
        pos = [float(origin[0]) + slots[k][0], float(origin[1]) + slots[k][1]]
        if isinstance(origin, list) and len(origin) == 3:
            pos.append(float(origin[2]))
        new["position"] = pos
        kept.append(new)
    data["team"] = [leader, *kept]
    if form.get("shape", "triangle") == "triangle":
        data["formation"] = {k: v for k, v in form.items() if k != "offsets"}
