"""``quadcosim fmu build|info|validate``: build, inspect and check the plant FMU.

A thin shell over :func:`quadcosim.fmu.build.ensure_fmu` and fmpy.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from quadcosim.fmu.build import BuildError, ensure_fmu


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``fmu`` subcommand's arguments."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="build Quadrotor.fmu if missing or older than its sources")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    i = sub.add_parser("info", help="print the FMU's variables, units and defaults")
    i.add_argument("fmu", nargs="?", type=Path, help="an FMU file (default: the project's)")
    v = sub.add_parser("validate", help="check the FMU with fmpy's validation")
    v.add_argument("fmu", nargs="?", type=Path, help="an FMU file (default: the project's)")


def validate(path: Path) -> list[str]:
    """Problems fmpy finds in an FMU (empty when valid)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))


def main(args: argparse.Namespace) -> int:
    """Run one ``fmu`` action; returns the exit status."""
    try:
        if args.action == "build":
            print(ensure_fmu(force=args.force))
            return 0
        path = args.fmu if args.fmu is not None else ensure_fmu()
    except BuildError as exc:
        print(f"quadcosim fmu: {exc}", file=sys.stderr)
        return 1
    if not path.is_file():
        print(f"quadcosim fmu: {path} does not exist", file=sys.stderr)
        return 1
    if args.action == "info":
        from fmpy import dump

        dump(str(path))
        return 0
    problems = validate(path)
    for problem in problems:
        print(problem)
    print(f"{path}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
    return 0 if not problems else 1
