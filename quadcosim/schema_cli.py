"""``quadcosim schema``: the JSON Schema of a scenario file (or of a process config), so editors
complete and check files as they are written, and the key tables of ``scenarios/README.md``.

Examples
--------
::

    quadcosim schema --out scenario.schema.json     # JSON Schema of a scenario file
    quadcosim schema --of gateway                   # of a gateway config, on standard output
    quadcosim schema --markdown                     # the README's key tables
    quadcosim schema --readme scenarios/README.md   # rewrite the README's generated tables
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quadcosim.core.schema.docs import FILES, json_schema, markdown_tables, update_readme


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``schema`` arguments."""
    parser.add_argument("--of", choices=FILES, default="scenario",
                        help="which file: a scenario (default), a gateway config or a controller run config")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write the JSON Schema here (default: standard output)")
    parser.add_argument("--markdown", action="store_true", help="print the scenario file's key tables (Markdown) instead")
    parser.add_argument("--readme", type=Path, metavar="FILE",
                        help="rewrite the generated key tables of FILE (e.g. scenarios/README.md) in place")


def write_schema(of: str = "scenario", out: str | Path | None = None) -> str:
    """The JSON Schema of ``of`` as text; also written to ``out`` when given."""
    text = json.dumps(json_schema(of), indent=2, ensure_ascii=False) + "\n"
    if out is not None:
        Path(out).write_text(text, encoding="utf-8")
    return text


def main(args: argparse.Namespace) -> int:
    """Entry of ``quadcosim schema``."""
    if args.readme is not None:
        path = Path(args.readme)
        try:
            text = path.read_text(encoding="utf-8")
            path.write_text(update_readme(text), encoding="utf-8")
        except (OSError, ValueError) as exc:
            print(f"quadcosim schema: {exc}", file=sys.stderr)
            return 2
        print(f"updated the key tables of {path}")
        return 0
    if args.markdown:
        for name, table in markdown_tables().items():
            sys.stdout.write(f"<!-- schema: {name} -->\n{table}<!-- /schema -->\n\n")
        return 0
    text = write_schema(args.of, args.out)
    if args.out is None:
        sys.stdout.write(text)
    else:
        print(f"wrote the JSON Schema of a {args.of} file to {args.out}")
    return 0
