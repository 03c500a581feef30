"""The blocks a report is made of, and their Markdown.

:mod:`quadcosim.results.report` builds a report as a list of blocks (:class:`Heading`,
:class:`Paragraph`, :class:`Table`, :class:`Picture`, …); :func:`to_markdown` writes them as
``report.md`` and :mod:`quadcosim.results.report_html` as ``report.html``, so the two always say
the same. Paragraph text may hold two marks, ```code``` and ``**bold**``, which both renderings
understand.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Heading:
    """A section heading; ``level`` 1 is the report's title."""

    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of text (```code``` and ``**bold**`` marks allowed)."""

    text: str


@dataclass(frozen=True)
class Notice:
    """A paragraph set apart (a partial run's warning)."""

    text: str


@dataclass(frozen=True)
class Bullets:
    """A bulleted list of short texts."""

    items: tuple[str, ...]


@dataclass(frozen=True)
class Table:
    """A table; cells are numbers, strings, booleans or None, formatted by :func:`format_cell`."""

    header: tuple[str, ...]
    rows: tuple[tuple[object, ...], ...]


@dataclass(frozen=True)
class Picture:
    """A figure: ``src`` is the image file relative to the report's folder. ``embed``: shown
    in place (PNG figures); otherwise the Markdown links it (the animation) and the HTML still
    shows it."""

    src: str
    caption: str
    paper: str = ""
    embed: bool = True


Block = Heading | Paragraph | Notice | Bullets | Table | Picture


def format_cell(x: object, digits: int = 4) -> str:
    """A table cell as text: numbers to ``digits`` significant digits, None and nan as —."""
    return _fmt(x, digits)


def _fmt(x: object, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "—"
        return f"{x:.{digits}g}"
    return str(x)


def _table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_fmt(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return lines


def to_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown (a blank line between blocks, ending with one newline)."""
    parts: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            parts.append("#" * b.level + " " + b.text)
        elif isinstance(b, Paragraph):
            parts.append(b.text)
        elif isinstance(b, Notice):
            parts.append("> " + b.text)
        elif isinstance(b, Bullets):
            parts.append("\n".join(f"- {item}" for item in b.items))
        elif isinstance(b, Table):
            parts.append("\n".join(_table(b.header, b.rows)))
        elif isinstance(b, Picture):
            paper = f" (paper fig. {b.paper})" if b.paper else ""
            alt = b.caption.replace("[", "(").replace("]", ")")  # brackets would end the alt text
            link = f"![{alt}]({b.src})" if b.embed else f"[{alt}]({b.src})"
            parts.append(f"### {b.caption}{paper}\n\n{link}")
        else:
            raise TypeError(f"not a report block: {b!r}")
    return "\n\n".join(parts).rstrip() + "\n"
