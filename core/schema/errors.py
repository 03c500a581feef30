"""Errors of the schema: every problem of a file as ``field.path: what is wrong; allowed: ...``.

Validators raise :func:`problem` (one problem where they stand) or :func:`problems` (several, at
paths below where they stand); :mod:`quadcosim.core.schema.messages` turns pydantic's
``ValidationError`` into the lines of a :class:`ScenarioError` or :class:`ConfigError`.
"""

from __future__ import annotations

from collections.abc import Sequence

from pydantic import ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

#: pydantic error type of the problems this package raises
PROBLEM = "quadcosim"

Loc = tuple[str | int, ...]


class SchemaError(ValueError):
    """A file does not fit its schema. ``errors`` lists every problem as ``field.path: problem; allowed: ...``."""

    def __init__(self, errors: list[str], source: str = "scenario") -> None:
        self.errors = list(errors)
        self.source = source
        lines = "\n".join(f"  - {e}" for e in self.errors)
        super().__init__(f"{source}: {len(self.errors)} error(s)\n{lines}")


class ScenarioError(SchemaError):
    """A scenario is invalid. ``errors`` lists every problem as ``field.path: problem; allowed: ...``."""


class ConfigError(SchemaError):
    """A process config (gateway, controller run) is invalid; ``errors`` lists every problem found."""

    def __init__(self, errors: list[str], source: str = "config") -> None:
        super().__init__(errors, source)


def problem(what: str, allowed: str | None = None) -> PydanticCustomError:
    """One problem, to raise in a validator: ``what`` is wrong, ``allowed`` (default: what the
    field declares) is what would do."""
    ctx: dict[str, str] = {"what": what}
    if allowed is not None:
        ctx["allowed"] = allowed
    return PydanticCustomError(PROBLEM, "{what}", ctx)


def problems(title: str, found: Sequence[tuple[Loc, str, str | None]], value: object = None) -> ValidationError:
    """Several problems, to raise in a validator: ``(loc, what, allowed)`` each, ``loc`` relative to
    where the validator stands (``()`` for there, ``("offset",)`` for a key below)."""
    details = [InitErrorDetails(type=problem(what, allowed), loc=tuple(loc), input=value) for loc, what, allowed in found]
    return ValidationError.from_exception_data(title, details)


def dotted(loc: Sequence[str | int]) -> str:
    """``("team", 1, "initial", "euler")`` → ``team[1].initial.euler``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out
