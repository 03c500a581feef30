"""The key tables of campaign files in ``scenarios/README.md``, generated from the campaign schema
(:mod:`quadcosim.campaign.schema`) as the scenario tables are from theirs, so the documentation
cannot disagree with what is validated.

Each table sits between ``<!-- campaign-schema: SECTION -->`` and ``<!-- /campaign-schema -->``
(markers of their own: ``quadcosim schema --readme`` rewrites the scenario tables only).
``python -m quadcosim.campaign.docs --readme scenarios/README.md`` rewrites them.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from quadcosim.campaign.schema import SECTIONS
from quadcosim.core.schema.docs import section_table

REGENERATE = "python -m quadcosim.campaign.docs --readme scenarios/README.md"
_BLOCK = re.compile(r"(<!-- campaign-schema: (?P<name>[\w.]+) -->\n)(?P<body>.*?)(<!-- /campaign-schema -->)", re.S)


def markdown_tables() -> dict[str, str]:
    """Section name → Markdown table, for every table of a campaign file."""
    return {name: section_table(name, model) for name, model in SECTIONS}


def readme_differences(text: str) -> list[str]:
    """The sections whose generated table in a README ``text`` is missing or differs from the schema."""
    found = {m["name"]: m["body"] for m in _BLOCK.finditer(text)}
    return [name for name, table in markdown_tables().items() if found.get(name) != table]


def update_readme(text: str) -> str:
    """``text`` with every campaign table replaced by the schema's (the markers must exist)."""
    tables = markdown_tables()
    missing = [name for name in tables if f"<!-- campaign-schema: {name} -->" not in text]
    if missing:
        raise ValueError(f"the README has no block for campaign section(s) {', '.join(missing)}: add "
                         f"'<!-- campaign-schema: NAME -->' and '<!-- /campaign-schema -->' lines where each goes")
    return _BLOCK.sub(lambda m: m.group(1) + tables.get(m["name"], m["body"]) + m.group(4), text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quadcosim.campaign.docs", description=__doc__.splitlines()[0])
    parser.add_argument("--readme", type=Path, metavar="FILE", help="rewrite the campaign tables of FILE in place")
    args = parser.parse_args(argv)
    if args.readme is None:
        for name, table in markdown_tables().items():
            sys.stdout.write(f"<!-- campaign-schema: {name} -->\n{table}<!-- /campaign-schema -->\n\n")
        return 0
    try:
        args.readme.write_text(update_readme(args.readme.read_text(encoding="utf-8")), encoding="utf-8")
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"updated the campaign tables of {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
